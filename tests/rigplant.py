"""An independent valve-cylinder "rig" for the identification tests (not ehservo's bench).

The equations below are written here from the textbook models (Merritt, *Hydraulic
Control Systems*, 1967: orifice flow ch. 3, chamber continuity ch. 5; the entrained
air law of Yu, Chen and Lu, 1994, as in Jelali and Kroll, *Hydraulic Servo-systems*,
2003, eq. 3.14), integrated with ``scipy.integrate.solve_ivp`` (RK45) over each
controller period with the command held (zero-order hold). Nothing of ehservo's
bench kernels, ``BenchPlant`` or its loop is used: the controller, the DAQ and the
recorder are this module's too. The rig differs from the bench in structure:

* spool overlap (dead band): the metering opening is ``sgn(xv) max(|xv| - lap, 0)``,
  ``lap`` a fraction of the rated opening (``LAP = 0.02``);
* a slower, better damped second-order spool (``omega_sv = 2 pi 70 rad/s, xi_sv =
  0.8``; the bench's Table 1 values are 628 rad/s and 0.5) with a rate limit;
* direction-dependent Stribeck friction (retraction 1.4 times extension) smoothed by
  ``v / sqrt(v^2 + v_t^2)`` instead of a tanh;
* a pressure-dependent bulk modulus (entrained air, 0.2 % by volume at atmosphere);
* unequal dead volumes (chamber 2 has 0.8 of chamber 1's);
* orifices with a piecewise (laminar below ``dp_t``, square root above) flow law.

The closed loop is a PI on the volt scale, ``u = kp e + ki int e`` with ``e = Kf (r -
y_meas)``, sampled at 1 ms, with a 12-bit ADC (+/-5 V) and DAC (+/-10 V), sensor noise
and one sample of computation delay: ehservo's ``pid`` controller with the ``fd``
estimator and that DAQ reproduces the controller exactly, so ``identify
--controller pid --estimator fd`` can be told what ran. Pressures are logged with
noise and a 12-bit ADC over [0, Ps]. ``write_csv`` writes ehservo's data contract.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
from scipy.integrate import solve_ivp

__all__ = ["RigTruth", "RigRecord", "simulate_rig", "multisine", "chirp", "rig_toml", "LAP"]

#: spool overlap of the test rig, fraction of the rated opening
LAP = 0.02


@dataclass(frozen=True)
class RigTruth:
    """The rig's true values (SI). Names follow ehservo where ehservo has the quantity."""

    Ps: float = 5.0e6
    beta_e: float = 8.2e8          # oil bulk modulus without air [Pa]
    air_fraction: float = 0.002    # entrained air by volume at atmospheric pressure
    polytropic_index: float = 1.4
    p_atm: float = 1.0e5
    stroke: float = 0.1
    Ap: float = 1.0e-3
    mt: float = 32.0
    Bp: float = 500.0
    Ksv: float = 0.0052            # flow gain per ampere beyond the lap, at Ps/2 drops [m^3/(s A)]
    rated_current: float = 0.04
    Ka: float = 0.004
    Kf: float = 50.0
    u0: float = 10.0
    Kc: float = 4.8e-13            # land leakage of each metering edge pair [m^3/(s Pa)]
    Ci: float = 2.5e-18            # leakage across the piston [m^3/(s Pa)]
    dead_volume_1: float = 2.2e-5
    dead_volume_2: float = 1.76e-5
    lap: float = LAP
    omega_sv: float = 2 * math.pi * 70.0
    xi_sv: float = 0.8
    spool_rate_limit: float = 60.0  # largest spool speed [rated openings per s]
    dp_t: float = 2.0e5            # laminar below this pressure drop [Pa]
    coulomb_extend: float = 120.0
    coulomb_retract: float = 168.0  # 1.4 x
    breakaway_ratio: float = 1.3
    stribeck_velocity: float = 0.008
    smoothing_velocity: float = 1.0e-3

    @property
    def Kor(self) -> float:
        """Orifice coefficient: flow ``Ksv i_rated`` per rated opening at a drop Ps/2."""
        return self.Ksv * self.rated_current / math.sqrt(0.5 * self.Ps)

    @property
    def Vt(self) -> float:
        """Swept volume of both chambers at mid stroke, ``2 Ap stroke`` [m^3]."""
        return 2.0 * self.Ap * self.stroke


@dataclass(frozen=True)
class RigDaq:
    """The rig's data acquisition (the same numbers go into ``rig_toml``'s ``[daq]``)."""

    ts: float = 1e-3
    noise_rms: float = 1.0e-3      # V at the sensor (20 um at 50 V/m)
    adc_bits: int = 12
    adc_range: float = 5.0
    dac_bits: int = 12
    dac_range: float = 10.0
    delay_samples: int = 1
    pressure_noise: float = 5.0e3  # Pa rms
    pressure_bits: int = 12


@dataclass
class RigRecord:
    """One logged experiment: columns of ehservo's data contract (SI)."""

    t: np.ndarray
    u: np.ndarray
    y: np.ndarray
    r: np.ndarray
    P1: np.ndarray
    P2: np.ndarray
    x_true: np.ndarray = field(repr=False, default=None)

    def write_csv(self, path: str | Path) -> Path:
        """``t [s],u [V],y [m],r [m],P1 [Pa],P2 [Pa]`` with a header row."""
        path = Path(path)
        cols = np.column_stack([self.t, self.u, self.y, self.r, self.P1, self.P2])
        np.savetxt(path, cols, delimiter=",", header="t [s],u [V],y [m],r [m],P1 [Pa],P2 [Pa]",
                   comments="", fmt="%.10g")
        return path


def _quantize(v: float, bits: int, full: float) -> float:
    q = 2.0 * full / 2.0**bits
    return min(max(round(v / q) * q, -full), full)


def _rhs(truth: RigTruth, i_cmd: float):
    """Right-hand side of the rig's 6 states ``x, v, P1, P2, xv, xv'`` for a held current."""
    g = truth
    kor = g.Kor
    xv_cmd = max(-1.0, min(1.0, i_cmd / g.rated_current))
    fc_ext, fc_ret = g.coulomb_extend, g.coulomb_retract
    wsv, xisv = g.omega_sv, g.xi_sv

    def flow_root(dp: float) -> float:
        if abs(dp) < g.dp_t:
            return dp / math.sqrt(g.dp_t)
        return math.copysign(math.sqrt(abs(dp)), dp)

    def beta(p: float) -> float:
        return effective_bulk_modulus(g, p)

    def f(_t, s):
        x, v, p1, p2, xv, xvd = s
        # spool: second order toward the command, speed limited (a flow-limited pilot stage)
        acc = wsv * wsv * (xv_cmd - xv) - 2.0 * xisv * wsv * xvd
        if (xvd >= g.spool_rate_limit and acc > 0) or (xvd <= -g.spool_rate_limit and acc < 0):
            acc = 0.0
        # metering opening beyond the overlap
        xe = math.copysign(max(abs(xv) - g.lap, 0.0), xv)
        if xe >= 0.0:
            q1 = kor * xe * flow_root(g.Ps - p1)
            q2 = -kor * xe * flow_root(p2)
        else:
            q1 = kor * xe * flow_root(p1)
            q2 = -kor * xe * flow_root(g.Ps - p2)
        q1 += g.Kc * ((g.Ps - p1) - p1)
        q2 += g.Kc * ((g.Ps - p2) - p2)
        qi = g.Ci * (p1 - p2)
        v1 = g.dead_volume_1 + g.Ap * (g.stroke + x)
        v2 = g.dead_volume_2 + g.Ap * (g.stroke - x)
        dp1 = beta(p1) / v1 * (q1 - qi - g.Ap * v)
        dp2 = beta(p2) / v2 * (q2 + qi + g.Ap * v)
        fc = fc_ext if v >= 0.0 else fc_ret
        fs = g.breakaway_ratio * fc
        ff = (fc + (fs - fc) * math.exp(-(v / g.stribeck_velocity) ** 2)) * v / math.sqrt(
            v * v + g.smoothing_velocity**2)
        dv = (g.Ap * (p1 - p2) - g.Bp * v - ff) / g.mt
        return [v, dv, dp1, dp2, xvd, acc]

    return f


def effective_bulk_modulus(truth: RigTruth, p: float) -> float:
    """Oil with entrained air at gauge pressure ``p`` (Yu, Chen and Lu 1994; Jelali and Kroll eq. 3.14).

    ``beta = beta_oil / (1 + a (p_atm / p_abs)^(1/n) (beta_oil / (n p_abs) - 1))``,
    ``p_abs = p + p_atm``, ``a`` the air fraction at atmospheric pressure.
    """
    pa = max(p, 0.0) + truth.p_atm
    ratio = (truth.p_atm / pa) ** (1.0 / truth.polytropic_index)
    return truth.beta_e / (1.0 + truth.air_fraction * ratio * (truth.beta_e / (truth.polytropic_index * pa) - 1.0))


def rest_pressures(truth: RigTruth) -> tuple[float, float]:
    """Chamber pressures at rest, spool centred inside the lap: ``Kc (Ps - 2P) = 0`` -> Ps/2."""
    return 0.5 * truth.Ps, 0.5 * truth.Ps


def multisine(t: np.ndarray, *, amp: float = 0.012, band: tuple[float, float] = (0.3, 8.0), n: int = 6,
              seed: int = 0) -> np.ndarray:
    """Sum of ``n`` log-spaced sines in ``band`` [Hz], random phases, peak ``amp``, 0.3-s ramp in."""
    gen = np.random.default_rng(seed)
    freqs = np.geomspace(band[0], band[1], n)
    phases = gen.uniform(0, 2 * np.pi, n)
    s = np.sum(np.sin(2 * np.pi * freqs[:, None] * t[None, :] + phases[:, None]), axis=0)
    s -= s[0]
    ramp = np.clip(t / 0.3, 0.0, 1.0)
    ramp = ramp * ramp * (3 - 2 * ramp)
    s = s * ramp
    return amp * s / np.max(np.abs(s))


def chirp(t: np.ndarray, *, amp: float = 0.010, band: tuple[float, float] = (0.2, 5.0)) -> np.ndarray:
    """Linear chirp ``amp sin(2 pi (f0 t + (f1 - f0) t^2 / 2T))`` with a 0.3-s ramp in."""
    f0, f1 = band
    big_t = t[-1]
    ramp = np.clip(t / 0.3, 0.0, 1.0)
    ramp = ramp * ramp * (3 - 2 * ramp)
    return amp * ramp * np.sin(2 * np.pi * (f0 * t + (f1 - f0) * t * t / (2 * big_t)))


def simulate_rig(reference: np.ndarray, *, truth: RigTruth = RigTruth(), daq: RigDaq = RigDaq(),
                 kp: float = 4.0, ki: float = 0.5, seed: int = 0) -> RigRecord:
    """Run the rig closed loop on ``reference`` (one value per sample of ``daq.ts``).

    The controller is a PI on the volt scale with conditional integration
    (stop integrating into saturation), the DAQ that of ``daq``; ``seed``
    draws the sensor and pressure noise (``numpy.random.Generator``).
    """
    gen = np.random.default_rng(seed)
    n = reference.size
    ts = daq.ts
    t = np.arange(n) * ts
    g = truth
    p10, p20 = rest_pressures(g)
    state = np.array([0.0, 0.0, p10, p20, 0.0, 0.0])
    y = np.empty(n)
    u = np.empty(n)
    xs = np.empty(n)
    p1 = np.empty(n)
    p2 = np.empty(n)
    integ = 0.0
    held = 0.0  # the command applied (one sample of delay)
    noise = gen.standard_normal(n)
    for k in range(n):
        ym = _quantize(g.Kf * state[0] + daq.noise_rms * noise[k], daq.adc_bits, daq.adc_range)
        e = g.Kf * reference[k] - ym
        uc = kp * e + ki * integ
        if not ((uc > g.u0 and e > 0.0) or (uc < -g.u0 and e < 0.0)):
            integ += e * ts
        uc = max(-g.u0, min(g.u0, uc))
        uc = _quantize(uc, daq.dac_bits, daq.dac_range)
        y[k], u[k], xs[k], p1[k], p2[k] = ym / g.Kf, uc, state[0], state[2], state[3]
        applied = held if daq.delay_samples else uc
        held = uc
        if k < n - 1:
            sol = solve_ivp(_rhs(g, g.Ka * applied), (0.0, ts), state, method="RK45", rtol=1e-6,
                            atol=[1e-9, 1e-7, 1.0, 1.0, 1e-7, 1e-5], first_step=ts / 4)
            state = sol.y[:, -1]
            state[2] = min(max(state[2], 0.0), g.Ps)
            state[3] = min(max(state[3], 0.0), g.Ps)
    qp = g.Ps / 2.0**daq.pressure_bits

    def logged(p):
        p = p + daq.pressure_noise * gen.standard_normal(n)
        return np.clip(np.rint(p / qp) * qp, 0.0, g.Ps)

    return RigRecord(t=t, u=u, y=y, r=reference.copy(), P1=logged(p1), P2=logged(p2), x_true=xs)


def rig_toml(truth: RigTruth = RigTruth(), daq: RigDaq = RigDaq()) -> str:
    """What an engineer knows of the rig: geometry, sensor, amplifier, supply, DAQ, and the
    valve datasheet's step response time (``[bench] spool_rate_limit``).

    The ``[plant]`` start values of the unknowns are Table 1's (``beta_e = 7e8``,
    ``mt = 25``, ``Ksv = 0.00579``, ...); ``identify`` gets them from here.
    """
    return (
        "[plant]\n"
        f"Ps = {truth.Ps!r}\nstroke = {truth.stroke!r}\nAp = {truth.Ap!r}\nVt = {truth.Vt!r}\n"
        f"Kf = {truth.Kf!r}\nKa = {truth.Ka!r}\nu0 = {truth.u0!r}\n"
        "[daq]\n"
        f"delay_samples = {daq.delay_samples}\nnoise_rms = {daq.noise_rms!r}\n"
        f"adc_bits = {daq.adc_bits}\nadc_range = {daq.adc_range!r}\n"
        f"dac_bits = {daq.dac_bits}\ndac_range = {daq.dac_range!r}\n"
        "[bench]\n"
        "# the valve datasheet's 0-100 % step response time, rounded to 1 ms, as a spool speed limit\n"
        f"spool_rate_limit = {datasheet_rate_limit(truth)!r}\n"
    )


def datasheet_rate_limit(truth: RigTruth = RigTruth()) -> float:
    """The spool speed limit an engineer reads off the valve's datasheet [1/s]: ``1 / T`` with
    ``T`` the 0-100 % step response time at the rig's rate limit, rounded to 1 ms (17 ms: 58.8/s
    for the rig's 60/s)."""
    step_ms = round(1000.0 / truth.spool_rate_limit)
    return 1000.0 / step_ms


def truth_values(truth: RigTruth = RigTruth()) -> dict[str, float]:
    """The true values of the quantities ``identify`` estimates, in ehservo's names.

    ``beta_e`` is Table 1's *effective* bulk modulus: the rig's oil-and-air modulus at
    the rest pressure Ps/2 (a model without an air law identifies that; 4 % below the
    oil's ``beta_oil`` here); ``beta_oil`` is the liquid's, what a model with the
    ``air`` element calls ``beta_e``.
    """
    return {"beta_e": effective_bulk_modulus(truth, 0.5 * truth.Ps), "beta_oil": truth.beta_e, "mt": truth.mt, "Ksv": truth.Ksv, "Bp": truth.Bp,
            "coulomb_force": truth.coulomb_extend, "spool_lap": truth.lap,
            "friction_asymmetry": truth.coulomb_retract / truth.coulomb_extend,
            "omega_sv": truth.omega_sv, "xi_sv": truth.xi_sv,
            "stribeck_velocity": truth.stribeck_velocity, "air_fraction": truth.air_fraction}


def with_changes(truth: RigTruth = RigTruth(), **changes) -> RigTruth:
    """A copy of ``truth`` with fields changed."""
    return replace(truth, **changes)


def main(argv: list[str] | None = None) -> None:
    """``python tests/rigplant.py --reference REF.csv --seed N --out rec.csv [--toml rig.toml]``.

    Plays a reference (``ehservo excite``'s CSV: ``t [s], r [m]`` at 1 ms) on the rig
    and writes the logged record; ``--toml`` also writes what an engineer knows
    of the rig (``rig_toml``).
    """
    import argparse

    ap = argparse.ArgumentParser(description="run the independent test rig on a reference")
    ap.add_argument("--reference", required=True, help="CSV with columns t [s], r [m] (ehservo excite)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", required=True)
    ap.add_argument("--toml")
    args = ap.parse_args(argv)
    with open(args.reference, encoding="utf-8") as fh:  # excite's first line is a '# written by' mark
        rows = [line for line in fh if not line.startswith("#")]
    ref = np.loadtxt(rows[1:], delimiter=",", ndmin=2)  # below the header t [s],r [m]
    if ref.ndim != 2 or ref.shape[1] < 2 or not np.allclose(np.diff(ref[:, 0]), RigDaq().ts, rtol=1e-3):
        raise SystemExit(f"error: {args.reference}: need columns t, r sampled every {RigDaq().ts} s")
    rec = simulate_rig(ref[:, 1], seed=args.seed)
    rec.write_csv(args.out)
    if args.toml:
        Path(args.toml).write_text(rig_toml())
    print(f"rig: wrote {args.out} ({ref.shape[0]} samples)" + (f" and {args.toml}" if args.toml else ""))


if __name__ == "__main__":
    main()
