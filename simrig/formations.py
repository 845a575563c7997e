"""Rock samples by depth: the concrete blocks drilled in Article 2 (A, B, 20 cm A over 40 cm B).

Depth is measured from the top of the rock sample, positive downward. A sample is a stack of
:class:`Layer`s; below the last layer there is no rock (the bit has left the bottom of the
block: target depth). Each layer says whether the simulated-founder layer (Eq. 17) applies in
it. In Article 2 the layer was applied to every experiment's ROP (it only acts above 7 cm/min,
which concrete B never reaches at 200 rpm below the stall WOB), so every preset turns it on;
``--no-founder`` / ``with_founder(False)`` turns it off everywhere.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace

from gateway.contract.errors import ConfigError
from simrig.bitrock import CONCRETE_A, CONCRETE_B, LabBitRock

#: Height of the cast concrete blocks, m.
BLOCK_HEIGHT_M = 0.6


@dataclass(frozen=True, slots=True)
class Layer:
    """One layer of rock: its bit-rock law, thickness and whether Eq. 17 applies in it."""

    rock: LabBitRock
    thickness_m: float
    founder: bool = True


@dataclass(frozen=True, slots=True)
class FormationStack:
    """Layers from the rock top down; ``layer_at(depth_m)`` is ``None`` below the last one."""

    name: str
    layers: tuple[Layer, ...]

    def __post_init__(self) -> None:
        if not self.layers:
            raise ConfigError(f'Formation "{self.name}" needs at least one layer')
        for layer in self.layers:
            if not layer.thickness_m > 0.0:
                raise ConfigError(
                    f'Layer thickness in formation "{self.name}" must be > 0 m, got {layer.thickness_m}'
                )

    @property
    def height_m(self) -> float:
        """Total thickness of the sample, m."""
        return sum(layer.thickness_m for layer in self.layers)

    @property
    def boundaries_m(self) -> tuple[float, ...]:
        """Depth of the bottom of each layer, m."""
        out, depth = [], 0.0
        for layer in self.layers:
            depth += layer.thickness_m
            out.append(depth)
        return tuple(out)

    def layer_at(self, depth_m: float) -> Layer | None:
        """The layer at ``depth_m`` below the rock top (the top layer above it, ``None`` below)."""
        bottom = 0.0
        for layer in self.layers:
            bottom += layer.thickness_m
            if depth_m < bottom:
                return layer
        return None

    def with_founder(self, enabled: bool) -> FormationStack:
        """The same stack with the founder layer switched on or off in every layer."""
        return replace(self, layers=tuple(replace(layer, founder=enabled) for layer in self.layers))


def concrete_a(height_m: float = BLOCK_HEIGHT_M) -> FormationStack:
    """A block of concrete A (Experiments 1-3), founder layer on."""
    return FormationStack("A", (Layer(CONCRETE_A, height_m, founder=True),))


def concrete_b(height_m: float = BLOCK_HEIGHT_M) -> FormationStack:
    """A block of concrete B (inert founder layer: B stays below 7 cm/min at 200 rpm)."""
    return FormationStack("B", (Layer(CONCRETE_B, height_m, founder=True),))


def layered(top_a_m: float = 0.2, bottom_b_m: float = 0.4) -> FormationStack:
    """Experiment 4: 20 cm of concrete A over 40 cm of the harder concrete B."""
    return FormationStack("AB", (Layer(CONCRETE_A, top_a_m, founder=True), Layer(CONCRETE_B, bottom_b_m, founder=True)))


#: CLI names of the presets.
FORMATIONS: dict[str, Callable[[], FormationStack]] = {"A": concrete_a, "B": concrete_b, "AB": layered}


def by_name(name: str) -> FormationStack:
    """The preset called ``name`` ("A", "B" or "AB"); raises :class:`ConfigError` otherwise."""
    try:
        return FORMATIONS[name.upper()]()
    except KeyError:
        raise ConfigError(f'Unknown formation "{name}": expected one of {", ".join(FORMATIONS)}') from None
