"""Full-scale rig for Articles 1-2: founder-type bit law, compliant drill string, PI autodriller, noisy sensors.

Stands in for the OpenLab simulator of Article 1 (8 1/2 in section at 2500 m) and Article 2 §6
(12 1/4 in section). Physics, per ``step(wob_sp_kg, rpm_sp, dt_s)``:

* Bit-rock law (:class:`FounderBitLaw`): Detournay-shaped depth of cut per revolution (phase I
  through the origin up to ``wob_star_kg``, linear phase II), ROP proportional to RPM, and a
  founder layer of the same form as Article 2 Eq. (17): ``ROP - c*(ROP - ROP_th)^d`` above
  ``ROP_th``. Its constants are fitted to the operating points each article reports (see the
  presets). Torque: off-bottom string torque plus a part proportional to WOB; never foundered.
* Drill string: an axial spring of compliance ``C_a`` (Article 2 Eq. 16):
  ``WOB*g = (x_block - x_bit) / C_a`` with positions measured downward; the bit advances at ROP.
* Autodriller: PI on the *noisy* measured WOB, commanding the block velocity (rate- and
  speed-limited), as on a field rig (Article 2 §6).
* Top drive: first-order RPM response.
* Sensors: white Gaussian noise on WOB, surface torque and block position, from an injected
  seeded ``numpy.random.Generator`` (Article 1 Table 2, Article 2 Table 2).

Pure: time advances only by ``dt_s``; no clock is read.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

G_M_S2 = 9.81


@dataclass(frozen=True)
class FounderBitLaw:
    """ROP(WOB, RPM) with phases I/II and a founder layer; surface torque linear in WOB."""

    rpm_ref: float
    #: Phase I/II transition WOB, kg, and the ROP there at ``rpm_ref``, m/h.
    wob_star_kg: float
    rop_star_m_h: float
    #: Phase II slope at ``rpm_ref``, (m/h)/kg.
    slope2_m_h_per_kg: float
    #: Founder layer: threshold ROP (m/h, scaled with RPM), coefficient c and exponent d.
    founder_rop_m_h: float
    founder_c: float
    founder_d: float = 1.5
    #: Surface torque = off-bottom torque + ``torque_per_kg_nm * WOB``.
    torque_off_bottom_nm: float = 2000.0
    torque_per_kg_nm: float = 0.4

    def efficient_rop_m_h(self, wob_kg: float, rpm: float) -> float:
        """Phase I/II ROP without the founder layer."""
        w = max(wob_kg, 0.0)
        if w < self.wob_star_kg:
            rop = self.rop_star_m_h * w / self.wob_star_kg
        else:
            rop = self.rop_star_m_h + self.slope2_m_h_per_kg * (w - self.wob_star_kg)
        return rop * max(rpm, 0.0) / self.rpm_ref

    def rop_m_h(self, wob_kg: float, rpm: float) -> float:
        """ROP with the founder layer (the threshold scales with RPM like the depth of cut)."""
        rop = self.efficient_rop_m_h(wob_kg, rpm)
        scale = max(rpm, 0.0) / self.rpm_ref
        threshold = self.founder_rop_m_h * scale
        if rop <= threshold or scale == 0.0:
            return rop
        # c*(x)^d in reference-RPM units, scaled back: keeps d(ROP)/d(WOB) independent of the RPM scale.
        excess = (rop - threshold) / scale
        return rop - scale * self.founder_c * excess**self.founder_d

    def torque_nm(self, wob_kg: float) -> float:
        """Surface torque on bottom, N·m."""
        return self.torque_off_bottom_nm + self.torque_per_kg_nm * max(wob_kg, 0.0)

    def j_optimum_kg(
        self, rpm: float, mu_m_h_per_kg: float, wob_max_kg: float = 40000.0, step_kg: float = 1.0
    ) -> float:
        """WOB maximising ``J = ROP - mu*WOB`` at ``rpm`` (brute force on a ``step_kg`` grid)."""
        wob = np.arange(0.0, wob_max_kg, step_kg)
        j = np.array([self.rop_m_h(w, rpm) for w in wob]) - mu_m_h_per_kg * wob
        return float(wob[int(np.argmax(j))])


#: Article 1 (8 1/2 in, 150 rpm): 23 m/h at 2000 kg; J = ROP - 0.005*WOB peaks at 4700 kg, 43 m/h.
ARTICLE1_LAW = FounderBitLaw(
    rpm_ref=150.0, wob_star_kg=1000.0, rop_star_m_h=10.0, slope2_m_h_per_kg=0.013,
    founder_rop_m_h=21.29375, founder_c=0.067623, torque_off_bottom_nm=2000.0, torque_per_kg_nm=0.73,
)
#: Article 2 §6 (12 1/4 in, 100 rpm): 30 m/h at 7000 kg, 54 at 10000, founder point 12000 kg / 64.5 m/h
#: (optimum of J = ROP - 0.0035*WOB), ~70 m/h at 15000 kg; torque reaches 6000 N·m near 10400 kg.
ARTICLE2_LAW = FounderBitLaw(
    rpm_ref=100.0, wob_star_kg=5000.0, rop_star_m_h=14.0, slope2_m_h_per_kg=0.008,
    founder_rop_m_h=55.3333, founder_c=0.097919, torque_off_bottom_nm=2000.0, torque_per_kg_nm=0.385,
)


@dataclass(frozen=True)
class SensorNoise:
    """Standard deviations of the white measurement noise (Table 2 of Articles 1 and 2)."""

    wob_kg: float = 0.0
    torque_nm: float = 0.0
    block_m: float = 0.0


#: Article 1 Table 2: v_h ~ N(0, 0.01) m, v_T ~ N(0, 167) N·m (WOB not noisy).
ARTICLE1_NOISE = SensorNoise(wob_kg=0.0, torque_nm=167.0, block_m=0.01)
#: Article 2 Table 2: WOB ~ N(0, 1000) kg, T ~ N(0, 333) N·m, h ~ N(0, 0.01) m.
ARTICLE2_NOISE = SensorNoise(wob_kg=1000.0, torque_nm=333.0, block_m=0.01)


@dataclass
class FullScaleConfig:
    """Rig, string and control parameters."""

    law: FounderBitLaw = ARTICLE2_LAW
    noise: SensorNoise = ARTICLE2_NOISE
    #: Axial drill-string compliance, m/N (≈ 2500 m of 5 in drill pipe).
    compliance_m_per_n: float = 3.3e-6
    #: Autodriller PI gains on the WOB error: (m/s)/kg and (m/s)/(kg·s).
    autodriller_kp: float = 3.0e-6
    autodriller_ki: float = 1.5e-7
    #: Block speed limit (m/s, both directions) and acceleration limit (m/s²).
    max_block_speed_m_s: float = 0.05
    max_block_accel_m_s2: float = 0.01
    #: Top-drive RPM time constant, s.
    tau_rpm_s: float = 5.0


@dataclass(frozen=True)
class FullScaleMeasurement:
    """What the rig's sensors report (noisy) plus the true values for plotting."""

    t_s: float
    wob_kg: float
    torque_nm: float
    block_pos_m: float  # downward from the start position
    rpm: float
    wob_true_kg: float
    torque_true_nm: float
    rop_true_m_h: float
    bit_depth_m: float


@dataclass
class FullScaleState:
    """Integrator states (positions downward from the start, bit on bottom at zero WOB)."""

    t_s: float = 0.0
    x_block_m: float = 0.0
    x_bit_m: float = 0.0
    v_block_m_s: float = 0.0
    rpm: float = 0.0
    integral_kg_s: float = 0.0
    meas: FullScaleMeasurement | None = field(default=None)


class FullScaleRig:
    """The full-scale plant; ``step(wob_sp_kg, rpm_sp, dt_s)`` returns the measurement at the end of the step."""

    def __init__(self, config: FullScaleConfig, rng: np.random.Generator) -> None:
        self.config = config
        self.rng = rng
        self.state = FullScaleState()
        self._wob_meas_kg = 0.0

    def true_wob_kg(self) -> float:
        """WOB from the string's stretch (0 when the block is above the spring's rest point)."""
        s = self.state
        return max(0.0, (s.x_block_m - s.x_bit_m) / self.config.compliance_m_per_n / G_M_S2)

    def step(self, wob_sp_kg: float, rpm_sp: float, dt_s: float) -> FullScaleMeasurement:
        """Autodriller and top drive act on the last measurement, then the string and bit advance."""
        cfg, s = self.config, self.state
        # PI autodriller on the noisy WOB it measured last step; anti-windup by clamping the integral.
        err = wob_sp_kg - self._wob_meas_kg
        s.integral_kg_s += err * dt_s
        i_max = cfg.max_block_speed_m_s / cfg.autodriller_ki
        s.integral_kg_s = min(max(s.integral_kg_s, -i_max), i_max)
        v_cmd = cfg.autodriller_kp * err + cfg.autodriller_ki * s.integral_kg_s
        v_cmd = min(max(v_cmd, -cfg.max_block_speed_m_s), cfg.max_block_speed_m_s)
        dv_max = cfg.max_block_accel_m_s2 * dt_s
        s.v_block_m_s += min(max(v_cmd - s.v_block_m_s, -dv_max), dv_max)
        s.rpm += (rpm_sp - s.rpm) * min(dt_s / cfg.tau_rpm_s, 1.0)
        s.x_block_m += s.v_block_m_s * dt_s
        wob = self.true_wob_kg()
        rop = cfg.law.rop_m_h(wob, s.rpm)
        # The bit cannot run ahead of the string: it stops when the spring is slack.
        s.x_bit_m = min(s.x_bit_m + rop / 3600.0 * dt_s, max(s.x_block_m, s.x_bit_m))
        s.t_s += dt_s
        wob = self.true_wob_kg()
        torque = cfg.law.torque_nm(wob) if wob > 0.0 else 0.0
        n = cfg.noise
        self._wob_meas_kg = wob + (n.wob_kg * self.rng.standard_normal() if n.wob_kg else 0.0)
        meas = FullScaleMeasurement(
            t_s=s.t_s,
            wob_kg=self._wob_meas_kg,
            torque_nm=torque + (n.torque_nm * self.rng.standard_normal() if n.torque_nm else 0.0),
            block_pos_m=s.x_block_m + (n.block_m * self.rng.standard_normal() if n.block_m else 0.0),
            rpm=s.rpm,
            wob_true_kg=wob,
            torque_true_nm=torque,
            rop_true_m_h=rop,
            bit_depth_m=s.x_bit_m,
        )
        s.meas = meas
        return meas


def with_noise(config: FullScaleConfig, noise: SensorNoise) -> FullScaleConfig:
    """A copy of ``config`` with other sensor noise (e.g. noise-free runs)."""
    return replace(config, noise=noise)
