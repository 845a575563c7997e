"""Controller run configuration (TOML): seeker kind and thesis preset, overrides, program, Zenoh.

Tables mirror the dataclasses below; unknown tables or keys and wrong types raise
:class:`~gateway.contract.errors.ConfigError` naming the key, so a typo never falls back to a default.
``deploy/rig/controller.toml`` documents every key. Example::

    rig_id = "sim0"
    [seeker]
    kind = "wob"              # "wob" (Article 2) | "wob_rpm" (Article 3)
    preset = "article2_lab"   # see PRESETS
    wob0_kg = 15.0
    torque_limit_nm = 4.5     # enables the torque constraint handling
    [program]
    target_depth_m = 0.5
    [zenoh]
    connect = ["tcp/127.0.0.1:7447"]
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from enum import Enum
from pathlib import Path
from typing import Any

from controller.program import DrillingProgram, ProgramConfig, Seeker, SeekerFactory
from gateway.contract.errors import ConfigError
from gateway.contract.keys import DEFAULT_RIG_ID, validate_rig_id
from gateway.contract.tomlconfig import NumberRule, TomlSchema


class SeekerKind(Enum):
    """Which extremum seeker optimises the drilling."""

    WOB = "wob"  # WOB only, constant RPM (Article 2)
    WOB_RPM = "wob_rpm"  # WOB and RPM (Article 3)


@dataclass(frozen=True)
class Preset:
    """A thesis parameter set: seeker kind and starting point (seeker tuning lives in controller.es)."""

    name: str
    kind: SeekerKind
    wob0_kg: float
    rpm: float
    torque_limit_nm: float | None
    description: str


#: The thesis presets, by name. The lab presets are Article 2's experiments 1-4 (Table 1
#: tuning: A = 2.5 kg, P = 40 s, mu = 0.1 cm/min/kg, gamma = 0.006 per 50 Hz sample).
PRESETS: dict[str, Preset] = {
    p.name: p
    for p in (
        Preset("article2_lab", SeekerKind.WOB, 15.0, 200.0, None,
               "Article 2 experiment 1: concrete A from 15 kg, no constraint"),
        Preset("article2_torque", SeekerKind.WOB, 15.0, 200.0, 4.5,
               "Article 2 experiment 2: as 1 with T_limit = 4.5 N.m (Kp 0.004, KI 0.01, SF 3)"),
        Preset("article2_high_start", SeekerKind.WOB, 35.0, 200.0, None,
               "Article 2 experiment 3: concrete A from 35 kg (founder region)"),
        Preset("article2_layered", SeekerKind.WOB, 28.0, 200.0, None,
               "Article 2 experiment 4: 20 cm A over 40 cm B from 28 kg"),
        Preset("article3_lab", SeekerKind.WOB_RPM, 15.0, 200.0, None,
               "WOB+RPM seeker (Article 3 structure) scaled to the lab rig"),
    )
}


@dataclass
class SeekerSettings:
    """``[seeker]``: kind, preset and overrides of the preset's starting point and limits."""

    kind: SeekerKind | None = None  # None: the preset's kind
    preset: str = "article2_lab"
    wob0_kg: float | None = None  # None: the preset's
    rpm: float | None = None  # RPM0; None: the preset's
    torque_limit_nm: float | None = None  # None: the preset's (None there: unconstrained)
    wob_min_kg: float | None = None
    wob_max_kg: float | None = None
    rpm_min: float | None = None
    rpm_max: float | None = None
    #: Warm start (controller.warmstart): a WOB step test inside the limits, then ES from the fitted
    #: optimum. Once a step test has finished, a resume after a halt continues from WOB0 without one.
    warm_start: bool = False
    #: Formation-change guard (controller.formation_guard): on a step of the drilling response drop
    #: the window, re-excite, and do not adapt on a gradient that mixes two formations.
    formation_guard: bool = False
    #: Objective: None = the seeker's own (wob: "rop_mu_wob", wob_rpm: "mse"); "rop_over_mse" for
    #: either, "mse" for wob too. The lab gains per objective are LAB_OBJECTIVE_TUNING's.
    objective: str | None = None
    #: Further keyword overrides passed to the seeker's preset constructor (numbers only).
    overrides: dict[str, float] = field(default_factory=dict)

    def __post_init__(self) -> None:
        # Also guards values set from the command line (with_overrides), not only TOML.
        for name in ("wob0_kg", "rpm", "torque_limit_nm", "wob_min_kg", "wob_max_kg", "rpm_min", "rpm_max"):
            value = getattr(self, name)
            if value is not None:
                _number(f"seeker.{name}", value)

    @property
    def preset_obj(self) -> Preset:
        return PRESETS[self.preset]

    @property
    def resolved_kind(self) -> SeekerKind:
        return self.kind if self.kind is not None else self.preset_obj.kind

    @property
    def resolved_wob0_kg(self) -> float:
        return self.wob0_kg if self.wob0_kg is not None else self.preset_obj.wob0_kg

    @property
    def resolved_rpm(self) -> float:
        return self.rpm if self.rpm is not None else self.preset_obj.rpm

    @property
    def resolved_torque_limit_nm(self) -> float | None:
        return self.torque_limit_nm if self.torque_limit_nm is not None else self.preset_obj.torque_limit_nm


@dataclass
class ZenohSettings:
    """``[zenoh]``: as the ``--mode/--connect/--listen/--zenoh-config`` options (CLI wins)."""

    mode: str | None = None
    connect: list[str] = field(default_factory=list)
    listen: list[str] = field(default_factory=list)
    config_file: str | None = None


@dataclass
class LoopSettings:
    """``[loop]``: Zenoh loop timing (wall seconds unless noted)."""

    state_hz: float = 5.0  # state/controller publication rate
    meas_timeout_s: float = 2.0  # no meas for this long while commanding -> halt
    tare_timeout_s: float = 3.0  # the tare query's own timeout
    exit_when_done: bool = False  # leave the process once the program is DONE
    max_resumes: int = 5  # re-tag attempts after halts before staying halted
    program_ttl_s: float = 5.0  # cmd/program older than this (rig s) is stale
    program_future_tolerance_s: float = 1.0  # cmd/program this far ahead of rig time (rig s) is rejected


@dataclass
class ControllerConfig:
    """Everything ``python -m controller run`` needs."""

    rig_id: str = DEFAULT_RIG_ID
    seeker: SeekerSettings = field(default_factory=SeekerSettings)
    program: ProgramConfig = field(default_factory=ProgramConfig)
    zenoh: ZenohSettings = field(default_factory=ZenohSettings)
    loop: LoopSettings = field(default_factory=LoopSettings)

    def __post_init__(self) -> None:
        validate_rig_id(self.rig_id)
        s = self.seeker
        if s.preset not in PRESETS:
            raise ConfigError(f"seeker.preset {s.preset!r} is not one of {', '.join(sorted(PRESETS))}")
        _check_pair("seeker.wob_min_kg", s.wob_min_kg, "seeker.wob_max_kg", s.wob_max_kg)
        _check_pair("seeker.rpm_min", s.rpm_min, "seeker.rpm_max", s.rpm_max)
        if self.loop.state_hz <= 0:
            raise ConfigError(f"loop.state_hz must be > 0, got {self.loop.state_hz}")

    def with_overrides(self, **seeker_fields: Any) -> ControllerConfig:
        """Copy with ``[seeker]`` fields replaced (None values are ignored), re-validated."""
        given = {k: v for k, v in seeker_fields.items() if v is not None}
        return replace(self, seeker=replace(self.seeker, **given))


def _check_pair(lo_name: str, lo: float | None, hi_name: str, hi: float | None) -> None:
    if lo is not None and hi is not None and not lo < hi:
        raise ConfigError(f"{lo_name} ({lo}) must be < {hi_name} ({hi})")


# --- loading -----------------------------------------------------------------------------------
#: Fields that may be zero (all other numbers must be > 0).
_NUMBERS = NumberRule.of(zero_ok={"wob_min_kg", "rpm_min", "ramp_rpm_wob_kg", "settle_s", "pull_off_clearance_m",
                                  "tare_settle_s"})


def _number(name: str, value: Any) -> float:
    return _NUMBERS.check(name, value)


def _seeker_kind(name: str, value: Any) -> SeekerKind:
    try:
        return SeekerKind(value)
    except ValueError:
        raise ConfigError(f"{name} must be one of {', '.join(k.value for k in SeekerKind)}, got {value!r}") from None


#: The controller TOML: one table per settings class (the shared strict loader of the contract).
SCHEMA = TomlSchema("controller config", {"seeker": SeekerSettings, "program": ProgramConfig,
                                          "zenoh": ZenohSettings, "loop": LoopSettings},
                    numbers=_NUMBERS, converters={"SeekerKind | None": _seeker_kind})


def config_from_dict(data: dict[str, Any]) -> ControllerConfig:
    """Build a :class:`ControllerConfig` from a parsed TOML document (strict)."""
    return ControllerConfig(**SCHEMA.from_dict(data))


def load_config(path: str | Path) -> ControllerConfig:
    """Read and validate a controller TOML file."""
    return ControllerConfig(**SCHEMA.load(path))


# --- building the seeker and the program -------------------------------------------------------
#: Lab-scale tuning of the WOB+RPM seeker (Article 3's structure; its Table 3 is for a 12 1/4 in
#: bit at 10^4 kg). MSE gradients on the lab rig are MPa per kg, hence no dead band (k = 0).
LAB_WOB_RPM_TUNING: dict[str, float] = {
    "amplitude_wob_kg": 1.0, "amplitude_rpm": 10.0, "period_wob_s": 40.0, "period_rpm_s": 20.0,
    "gain_wob_kg_s": 0.1, "gain_rpm_s": 0.5, "k_wob_mpa_per_kg": 0.0, "k_rpm_mpa_per_rpm": 0.0,
    "sigma_wob_mpa_per_kg": 2.0, "sigma_rpm_mpa_per_rpm": 0.5, "dt_s": 0.02, "bit_diameter_in": 2.8 / 2.54,
    "safety_factor": 1.0, "kp_kg_per_nm": 0.002, "ki_kg_per_nm_s": 0.005, "reactive_avg_s": 1.0,
}  # fmt: skip
#: Lab rig input limits used unless [seeker] overrides them (the top drive stalls near 50 kg).
LAB_WOB_MAX_KG = 45.0
LAB_RPM_MIN = 60.0
LAB_RPM_MAX = 250.0
#: Torque limit of the WOB+RPM seeker when none is configured, N.m: minimising MSE on the lab
#: rig drives WOB to its limit (founder flattens ROP, torque keeps growing), so keep a margin to
#: the 7.2 N.m stall (the thesis: T_limit below the system limit).
LAB_WOB_RPM_TORQUE_LIMIT_NM = 5.5


#: Lab gains when another objective than the seeker's own is chosen: the adaptation speed per kg
#: of gradient must match the objective's units (ROP/MSE: ~1e-3 (m/h)/MPa per kg in concrete A,
#: MSE: ~2-4 MPa per kg in phase II). Untuned beyond order of magnitude (see docs).
LAB_OBJECTIVE_TUNING: dict[tuple[str, str], dict[str, float]] = {
    ("wob", "rop_over_mse"): {"gain": 30.0},
    ("wob", "mse"): {"gain": 0.01},
    ("wob_rpm", "rop_over_mse"): {"sigma_wob_mpa_per_kg": 1e-3, "sigma_rpm_mpa_per_rpm": 2e-4},
}


def seeker_factory(settings: SeekerSettings) -> SeekerFactory:
    """``factory(wob0_kg, rpm0) -> seeker`` for ``[seeker]``; bad overrides raise ConfigError now."""
    from controller.es import AprioriLimits, WobRpmSeeker, WobSeeker

    limits = AprioriLimits(
        wob_min_kg=settings.wob_min_kg if settings.wob_min_kg is not None else 0.0,
        wob_max_kg=settings.wob_max_kg if settings.wob_max_kg is not None else LAB_WOB_MAX_KG,
        rpm_min=settings.rpm_min if settings.rpm_min is not None else LAB_RPM_MIN,
        rpm_max=settings.rpm_max if settings.rpm_max is not None else LAB_RPM_MAX,
    )
    torque = settings.resolved_torque_limit_nm
    if torque is None and settings.resolved_kind is SeekerKind.WOB_RPM:
        torque = LAB_WOB_RPM_TORQUE_LIMIT_NM
    common: dict[str, Any] = {"limits": limits, "torque_limit_nm": math.inf if torque is None else torque}
    if settings.formation_guard:
        from controller.formation_guard import GuardConfig

        common["formation_guard"] = GuardConfig()
    extra: dict[str, Any] = {}
    if settings.objective is not None:
        extra["objective"] = settings.objective
        extra.update(LAB_OBJECTIVE_TUNING.get((settings.resolved_kind.value, settings.objective), {}))
    extra.update(settings.overrides)

    if settings.resolved_kind is SeekerKind.WOB:
        def factory(wob0_kg: float, rpm0: float) -> Seeker:
            return WobSeeker.article2_lab(wob0=wob0_kg, rpm=rpm0, **{**common, **extra})
    else:
        def factory(wob0_kg: float, rpm0: float) -> Seeker:
            return WobRpmSeeker.article3(wob0=wob0_kg, rpm0=rpm0, **{**LAB_WOB_RPM_TUNING, **common, **extra})

    try:
        factory(settings.resolved_wob0_kg, settings.resolved_rpm)  # validate the overrides up front
    except (TypeError, ValueError) as e:
        raise ConfigError(f"[seeker] cannot build the {settings.resolved_kind.value} seeker: {e}") from e
    if settings.warm_start:
        return _warm_first(factory)
    return factory


def _warm_first(factory: SeekerFactory) -> SeekerFactory:
    """Seekers are wrapped in a warm start until one finishes its step test; later ones (resumes
    after a halt) start from the WOB0 reached, as usual."""
    from controller.warmstart import StepTestConfig, WarmStart

    last: list[WarmStart] = []

    def warm_factory(wob0_kg: float, rpm0: float) -> Seeker:
        seeker = factory(wob0_kg, rpm0)
        if last and not last[-1].testing:
            return seeker
        # Both seekers get the WOB staircase: on the lab block the 2-D test (StepTestConfig.lab_2d)
        # measured worse for the WOB+RPM seeker (docs/bench.md, "WOB+RPM on the lab bench").
        warm = WarmStart(seeker, StepTestConfig.lab())  # type: ignore[arg-type]
        last[:] = [warm]
        return warm

    return warm_factory


def build_program(config: ControllerConfig) -> DrillingProgram:
    """The drilling program with the configured seeker, starting at the configured WOB0/RPM0."""
    s = config.seeker
    return DrillingProgram(config.program, seeker_factory(s), s.resolved_wob0_kg, s.resolved_rpm)
