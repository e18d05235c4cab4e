"""The virtual test bench: a nonlinear valve-controlled cylinder (docs/equations.md §8).

``BenchPlant`` (``--plant bench``) adds to the linear models of
``ehservo.model.linear`` the effects that the paper's simulations ignore and its test
bench has. It runs in the same compiled loop as the linear plants, with the
command held over each controller period (zero-order hold), integrated by the
run's integrator (``ehservo.model.integrator``): by default Dormand-Prince 5(4)
with error control (``bench_adaptive.py``), or classic Runge-Kutta (RK4,
``bench_step`` below) with ``substeps`` sub-steps per period (default 10).

States (SI; CSV column names in brackets)::

    x_pos [x_pos]  piston position [m], 0 = mid-stroke, + extends chamber 1
    x_vel [x_vel]  piston velocity [m/s]
    P1, P2 [P1, P2] chamber pressures [Pa] (tank = 0, supply = Ps)
    xv    [spool_pos] spool position, normalised: 1 = the opening of the rated current
    xv'   [spool_vel] spool velocity [1/s]
    Ps'   [P_supply] supply pressure at the valve [Pa] (= Ps without supply droop)

Equations: ``model/bench_equations.py`` (the right-hand side and the limits, compiled, with
the equations written out beside the code: amplifier and spool, paper Eqs. 2-3; orifices,
leakage and chambers, docs/equations.md §8; force balance, paper Eq. 4; the hardware effects
of issue 20, off at their defaults). Every effect can be switched off by a flag of
``BenchParameters``.

With the nonlinear effects off (``BenchParameters.linear()``), at mid-stroke
and for small signals, the bench linearises exactly to the paper's Eq. (5)
behind the valve, with ``Vt`` replaced by ``2 V0 = Vt + 2 V_dead``, and so to
the fifth-order model of docs/equations.md §3.3 with that ``Vt``
(``BenchPlant.linear_equivalent()``; its omega_h / xi_h formulas drop the term
``Kce Bp / Ap^2`` ~ 2e-4): the orifice coefficient ``Kor`` is derived so that
the flow gain at the rest pressures is ``Ksv`` per ampere, the land leakage
gives ``Kc`` and the piston leakage ``Ctp``. ``docs/bench.md`` gives the
defaults and where each comes from.

Limits (stops, pressure bounds) are unilateral constraints: inside the
right-hand side a state at its bound with a derivative pointing outwards gets
that derivative set to zero (the contact or relief force absorbs it). A
sub-step in which the piston or the spool reaches its stop is split at the
contact (inelastic impact: the outward velocity is lost), and after every
sub-step the state is projected back onto the admissible set. The right-hand
side stays bounded, so RK4 is well posed; the stiffness left is bounded by the
laminar transition ``dp_t`` of the orifices, the friction smoothing velocity
``v_t`` and the dead volume (``BenchPlant.stiffness``), and a sub-step beyond
RK4's stability limit makes the run fail (NaN, ``SimulationError``) rather
than return a result the projections would only make look plausible.

Examples
--------
>>> plant = BenchPlant()
>>> plant.state_names
('x_pos', 'x_vel', 'P1', 'P2', 'spool_pos', 'spool_vel', 'P_supply')
>>> lin = plant.linear_equivalent()
>>> lin.name, round(lin.params.omega_h, 1)
('linear5', 683.1)
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any, ClassVar, Mapping

import numpy as np
from numba import njit

from ehservo.core.checks import check_finite
from ehservo.model.parameters import SystemParameters
from ehservo.core.layout import Layout
from ehservo.model.base import Plant
from ehservo.model.bench_parameters import BENCH_FLAGS, BenchParameters
from ehservo.model.bench_equations import (  # the compiled right-hand side and limits
    BENCH_LAYOUT, _AIR, _AMP, _AP, _BETA, _BP, _CEP, _CIP, _DPT, _FC, _FRATIO, _FS, _F_AIR, _F_FRICTION,
    _F_LAP, _F_LEAK, _F_ORIFICE, _F_PLIM, _F_RATE, _F_SPOOL, _F_STOPS, _F_SUPPLY, _F_VALVE, _GCMD, _INV_N,
    _INV_TAU, _KC, _KOR, _LAP, _LMAX, _LOG_PATM, _MT, _PATM, _PS, _QR, _SGAIN, _SRATE, _STROKE, _V0, _V02, _VS,
    _VT, _WSV, _XISV, _XVMAX, _crossing, _derivs, _project, _spool_command, _unpack, bench_mech,
    bench_rhs, bench_state,
)
from ehservo.model.linear import Linear3Plant, Linear5Plant, LinearPlant

__all__ = [
    "BenchParameters",
    "BenchPlant",
    "BENCH_FLAGS",
    "bench_step",
    "bench_mech",
    "bench_state",
    "bench_rhs",
    "RK4_LIMIT",
]


#: RK4's stability limit on the negative real axis, h |lambda| (2.785...)
RK4_LIMIT = 2.78
#: states smaller than this (in SI) are set to 0 after each period (no subnormals)
_TINY = 1e-150


@dataclass(frozen=True)
class BenchPlant(Plant):
    """The nonlinear virtual bench (see the module docstring for the equations).

    Parameters
    ----------
    params : SystemParameters
        Table 1 parameters (Ps, beta_e, stroke, Ap, Vt, Ctp, mt, Bp, Kc, Ksv,
        omega_sv, xi_sv, Kf, Ka).
    bench : BenchParameters
        Effects, their switches and parameters.

    Notes
    -----
    The default data-acquisition path of a bench run is ``Daq.bench()``
    (12-bit ADC and DAC, one LSB of sensor noise, one sample delay) and the
    default state source the Kalman ``Observer()`` on the third-order model (see
    ``default_estimator``).
    """

    bench: BenchParameters = field(default_factory=BenchParameters)

    name: ClassVar[str] = "bench"
    layout: ClassVar[Layout] = BENCH_LAYOUT
    family: ClassVar[str] = "bench"
    # the loop's kernels: one loop per integrator (ehservo.model.integrator; this module's RK4
    # bench_step or the adaptive DP54 of bench_adaptive), so a run compiles only its own
    kernel_module: ClassVar[str] = "ehservo.model.bench_loop"
    step_kernels: ClassVar[Mapping[str, str]] = {"rk4": "bench_loop_step_rk4", "dp54": "bench_loop_step_dp54"}
    state_kernel: ClassVar[str] = "bench_loop_state"
    mech_kernel: ClassVar[str] = "bench_mech"
    default_estimator_name: ClassVar[str] = "observer"
    default_daq_name: ClassVar[str] = "bench"
    state_names: ClassVar[tuple[str, ...]] = ("x_pos", "x_vel", "P1", "P2", "spool_pos", "spool_vel",
                                              "P_supply")
    state_units: ClassVar[tuple[str, ...]] = ("m", "m/s", "Pa", "Pa", "1", "1/s", "Pa")
    default_substeps: ClassVar[int] = 10

    def __post_init__(self) -> None:
        if not isinstance(self.params, SystemParameters):
            raise ValueError(f"params: must be SystemParameters (got {type(self.params).__name__})")
        if not isinstance(self.bench, BenchParameters):
            raise ValueError(f"bench: must be BenchParameters (got {type(self.bench).__name__})")

    # ------------------------------------------------------------ derived values
    @property
    def V0(self) -> float:
        """Chamber 1 volume at mid-stroke ``Vt/2 + V_dead`` [m^3]."""
        return 0.5 * self.params.Vt + self.bench.dead_volume

    @property
    def V02(self) -> float:
        """Chamber 2 volume at mid-stroke ``Vt/2 + dead_volume_ratio V_dead`` [m^3]."""
        return 0.5 * self.params.Vt + self.bench.dead_volume * self.bench.dead_volume_ratio

    @property
    def leakage_coefficients(self) -> tuple[float, float]:
        """``(Cip, Cep)`` [m^3/(s Pa)], zeros when leakage is switched off."""
        if not self.bench.leakage:
            return 0.0, 0.0
        f = self.bench.external_leakage_fraction
        return (1.0 - f) * self.params.Ctp, 2.0 * f * self.params.Ctp

    def _land_pressure(self, ps: float) -> float:
        """Rest pressure of a chamber behind closed edges: ``Kc ps / (2 Kc + Cep)``."""
        kc = self.params.Kc
        cep = self.leakage_coefficients[1]
        if 2.0 * kc + cep == 0.0:
            return 0.5 * ps
        return kc * ps / (2.0 * kc + cep)

    def _rest_chamber_pressure(self, ps: float) -> float:
        """Rest pressure of both chambers with the spool centred and supply pressure ``ps``."""
        e = self.bench.spool_lap
        if e >= 0.0 or not self.bench.orifice or ps <= 0.0:  # centre edges closed (or linear flow: no net flow)
            return self._land_pressure(ps)
        from scipy.optimize import brentq

        kor, kc, cep = self.orifice_coefficient, self.params.Kc, self.leakage_coefficients[1]

        def balance(pr: float) -> float:  # underlap: P and T edges both open by -e
            return kor * -e * (self._ssqrt(ps - pr) - self._ssqrt(pr)) + kc * (ps - 2.0 * pr) - cep * pr

        return float(brentq(balance, 0.0, ps, xtol=1e-9, rtol=4 * np.finfo(float).eps))

    def _rest_supply_flow(self, pr: float, ps: float) -> float:
        """Flow through the two P edges at rest, spool centred (0 unless underlapped)."""
        e = self.bench.spool_lap
        if e >= 0.0:
            return 0.0
        if self.bench.orifice:
            return 2.0 * self.orifice_coefficient * -e * self._ssqrt(ps - pr)
        return 2.0 * self.params.Ksv * self.bench.rated_current * -e

    @property
    def rest_state(self) -> tuple[float, float]:
        """``(P0, Ps0)``: chamber and supply pressures [Pa] at rest, spool centred.

        Closed centre (``spool_lap >= 0``): each chamber balances the land
        leakage ``Kc (Ps - 2 P)`` against the external leakage ``Cep P``:
        ``P0 = Kc Ps / (2 Kc + Cep)``, no flow through the edges, ``Ps0 = Ps``.
        Underlap with orifices: ``Kor (-e) (ssqrt(Ps0 - P0) - ssqrt(P0)) + Kc (Ps0 - 2 P0)
        - Cep P0 = 0`` (brentq), and with a supply droop ``Ps0 = Ps - drop Q_s / Q_rated``,
        ``Q_s = 2 Kor (-e) ssqrt(Ps0 - P0)`` (nested brentq).
        """
        ps = self.params.Ps
        bp = self.bench
        if bp.supply_drop == 0.0 or bp.spool_lap >= 0.0:
            return self._rest_chamber_pressure(ps), ps
        from scipy.optimize import brentq

        gain = bp.supply_drop / (self.params.Ksv * bp.rated_current)

        def droop(psup: float) -> float:
            return psup - ps + gain * self._rest_supply_flow(self._rest_chamber_pressure(psup), psup)

        psup = float(brentq(droop, 0.0, ps, xtol=1e-9, rtol=4 * np.finfo(float).eps))
        return self._rest_chamber_pressure(psup), psup

    @property
    def rest_pressure(self) -> float:
        """Chamber pressure P0 at rest with the spool centred [Pa] (see ``rest_state``).

        With a closed centre (default): ``P0 = Kc Ps / (2 Kc + Cep)``, each chamber
        balancing the land leakage ``Kc (Ps - 2 P)`` against the external leakage ``Cep P``.
        """
        return self.rest_state[0]

    def _ssqrt(self, dp: float) -> float:
        dpt = self.bench.transition_pressure
        return dp / (dp * dp + dpt * dpt) ** 0.25

    @property
    def orifice_coefficient(self) -> float:
        """``Kor`` [m^3/s per unit spool opening per sqrt(Pa)].

        Chosen so that the load flow gain of the critical-centre valve at its
        rest pressures (``Kc Ps / (2 Kc + Cep)``) equals ``Ksv * rated_current``
        per unit opening, i.e. ``Ksv`` per ampere. A lap does not change it: it
        is the metering coefficient of an edge per unit opening (the port
        width), and a lapped edge opens ``xv - e`` instead of ``xv``.
        """
        p0 = self._land_pressure(self.params.Ps)
        q_rated = self.params.Ksv * self.bench.rated_current
        return 2.0 * q_rated / (self._ssqrt(self.params.Ps - p0) + self._ssqrt(p0))

    def bulk_modulus(self, pressure: float | np.ndarray) -> float | np.ndarray:
        """Effective bulk modulus [Pa] at gauge pressure ``pressure`` [Pa].

        ``beta_e`` of Table 1 (the pure liquid) without entrained air; with an
        air volume fraction ``f`` at atmospheric pressure ``pa``, polytropic index
        ``n`` and ``p = pressure + pa`` (absolute)::

            beta = beta_e (1 + R) / (1 + R beta_e / (n p)),
            R = a (pa / p)^(1/n) exp((p - pa) / beta_e),   a = f / (1 - f)

        ``R`` is the gas-to-liquid volume ratio at ``p`` (liquid of constant bulk
        modulus, gas polytropic), and ``beta = -V dp/dV`` of their sum: the
        liquid-with-entrained-gas law of Simscape Fluids (MathWorks, Hydraulic
        Fluid / Constant Volume Hydraulic Chamber blocks), there without the
        liquid's own compression in ``R`` (the ``exp`` factor, 0.7 % at 5 MPa);
        review: Gholizadeh, Burton & Schoenau, Fluid bulk modulus: a literature
        survey, Int. J. Fluid Power 12(3), 2011.
        """
        bp = self.bench
        beta = self.params.beta_e
        if bp.air_fraction == 0.0:
            return np.full_like(np.asarray(pressure, dtype=float), beta)[()]
        pa = bp.atmospheric_pressure
        n = bp.polytropic_index
        p = np.maximum(np.asarray(pressure, dtype=float) + pa, 1e-3 * pa)
        r = bp.air_fraction / (1.0 - bp.air_fraction) * (pa / p) ** (1.0 / n) * np.exp((p - pa) / beta)
        return (beta * (1.0 + r) / (1.0 + r * beta / (n * p)))[()]

    @property
    def bulk_modulus_max(self) -> float:
        """Largest effective bulk modulus over chamber pressures in [0, Ps] [Pa] (<= beta_e)."""
        if self.bench.air_fraction == 0.0:
            return self.params.beta_e
        grid = np.linspace(0.0, self.params.Ps, 257)
        return float(min(self.params.beta_e, np.max(self.bulk_modulus(grid))))

    def _max_edge_opening(self) -> float:
        """Largest total opening of the two edges of one chamber (spool at its stop)."""
        e, xm = self.bench.spool_lap, self.bench.spool_max
        return xm if e >= 0.0 else max(xm - e, -2.0 * e)

    def stiffness(self, substeps: int | None = None, ts: float = 1e-3) -> dict[str, float]:
        """Worst-case eigenvalue magnitudes [1/s] of the fast effects and ``h * lambda``.

        RK4 is stable for ``h |lambda| < 2.78`` (real axis; 2.83 on the
        imaginary axis). The compiled step refuses a sub-step ``h = ts /
        substeps`` with ``h * max(lambda) > 2.78``: it sets the state to NaN,
        so the run fails with ``SimulationError`` instead of returning a
        result that the projections onto the limits would only make look
        plausible.

        Returns
        -------
        dict
            ``orifice``: ``beta_max / V_dead,min * Kor * x_open / sqrt(dp_t)``, a
            fully open valve with a pressure drop near zero and the smaller
            chamber at its dead volume (the piston pressed against a stop);
            ``x_open`` is ``spool_max`` (``spool_max - e`` or ``-2 e`` with an
            underlap e < 0); ``beta_max`` is the largest effective bulk modulus
            on [0, Ps] (``beta_e`` without air, lower with it);
            ``friction``: ``Fs max(1, friction_asymmetry) / (mt v_t)``;
            ``valve``: the faster spool eigenvalue, ``omega_sv`` for
            ``xi_sv <= 1``, ``omega_sv (xi_sv + sqrt(xi_sv^2 - 1))`` above;
            ``hydraulic``: the hydraulic natural frequency at the worse stroke
            end, ``sqrt(beta_max Ap^2 / mt (1/V_d1 + 1/(Vt + V_d2)))`` (or 1 <-> 2);
            ``supply``: ``(1 + drop / Q_rated * 2 Kor x_open / sqrt(dp_t)) / tau``
            with a supply droop (the lag and the supply edges' flow), else 0;
            and ``h_lambda_max`` for ``h = ts / substeps``.
        """
        p, bp = self.params, self.bench
        h = ts / (self.default_substeps if substeps is None else substeps)
        vd1 = bp.dead_volume
        vd2 = bp.dead_volume * bp.dead_volume_ratio
        vd = min(vd1, vd2)
        beta = self.bulk_modulus_max
        xopen = self._max_edge_opening()
        fs = bp.static_force * max(1.0, bp.friction_asymmetry)
        xi = p.xi_sv
        valve = p.omega_sv if xi <= 1.0 else p.omega_sv * (xi + math.sqrt(xi * xi - 1.0))
        supply = 0.0
        if bp.supply_drop > 0.0:
            edges = (2.0 * self.orifice_coefficient * xopen / math.sqrt(bp.transition_pressure)
                     if bp.orifice else 0.0)
            supply = (1.0 + bp.supply_drop / (p.Ksv * bp.rated_current) * edges) / bp.supply_time_constant
        out = {
            "orifice": (beta / vd * self.orifice_coefficient * xopen
                        / math.sqrt(bp.transition_pressure)) if bp.orifice else 0.0,
            "friction": fs / (p.mt * bp.smoothing_velocity) if bp.friction else 0.0,
            "valve": valve if bp.valve_dynamics else 0.0,
            "hydraulic": math.sqrt(beta * p.Ap**2 / p.mt * max(1.0 / vd1 + 1.0 / (p.Vt + vd2),
                                                                1.0 / vd2 + 1.0 / (p.Vt + vd1))),
            "supply": supply,
        }
        out["h_lambda_max"] = h * max(out.values())
        return out

    def linear_parameters(self) -> SystemParameters:
        """Table 1 parameters of the linear model this bench linearises to at mid-stroke.

        ``Vt`` becomes ``2 V0 = Vt + 2 V_dead`` (the chamber stiffness sees the
        dead volume; with unequal dead volumes ``4 V01 V02 / (V01 + V02)``, the
        same hydraulic stiffness ``beta Ap^2 (1/V01 + 1/V02)``), ``beta_e`` the
        effective bulk modulus at the rest pressure (entrained air) and ``Ctp``
        becomes ``Cip + Cep/2`` (0 with leakage off). The lap (dead band or
        doubled gain near the centre) and the supply droop have no linear
        counterpart: the linear model is the one of the valve beyond the lap.
        """
        cip, cep = self.leakage_coefficients
        if self.bench.dead_volume_ratio == 1.0:
            vt = 2.0 * self.V0
        else:
            vt = 4.0 * self.V0 * self.V02 / (self.V0 + self.V02)
        changes = {"Vt": vt, "Ctp": cip + 0.5 * cep}
        if self.bench.air_fraction > 0.0:
            changes["beta_e"] = float(self.bulk_modulus(self.rest_pressure))
        return self.params.replace(**changes)

    def linear_equivalent(self) -> LinearPlant:
        """``Linear5Plant`` (or ``Linear3Plant`` without valve dynamics) of the linearisation."""
        cls = Linear5Plant if self.bench.valve_dynamics else Linear3Plant
        return cls(self.linear_parameters())

    # ------------------------------------------------------------ plant interface
    def initial_state(self, position: float = 0.0) -> np.ndarray:
        """At rest at ``position`` [m]: pressures ``rest_state`` (P1 = P2 = P0, P_supply), spool centred."""
        position = check_finite("position", position)
        if abs(position) > self.params.stroke:
            raise ValueError(f"position: must be within +/-stroke = {self.params.stroke} m (got {position!r})")
        p0, ps0 = self.rest_state
        return np.array([position, 0.0, p0, p0, 0.0, 0.0, ps0])

    # The default state source, ``default_estimator_name = "observer"``: ``Observer()``, the
    # Kalman filter on the nominal third-order model.

    # Chosen by running every registered controller on the bench (bench DAQ,
    # 20-mm step and 20-mm / 1-Hz sine; docs/bench.md): with it the sliding
    # mode controllers track without chattering, while with the true state,
    # the fifth-order observer or finite differences they chatter at the
    # +/-10 V limit, and with the Levant differentiator they track with
    # larger errors. Its y' and y'' follow the third-order model's immediate
    # response to the applied command (the model the SMC-type laws are
    # designed on) instead of the valve-lagged true motion.
    # The default DAQ, ``default_daq_name = "bench"``: ``Daq.bench()``, 12-bit ADC and DAC, one
    # LSB of sensor noise, one sample of delay.

    def packed(self, model: SystemParameters, ts: float) -> dict[str, float]:
        """Values of ``BENCH_LAYOUT`` (``model`` and ``ts`` unused)."""
        p, bp = self.params, self.bench
        cip, cep = self.leakage_coefficients
        inf = math.inf
        pp = np.zeros(BENCH_LAYOUT.size)
        pp[_PS] = p.Ps
        pp[_BETA] = p.beta_e
        pp[_AP] = p.Ap
        pp[_V0] = self.V0
        pp[_MT] = 1.0 / p.mt
        pp[_BP] = p.Bp
        pp[_KC] = p.Kc
        pp[_CIP] = cip
        pp[_CEP] = cep
        pp[_KOR] = self.orifice_coefficient
        pp[_QR] = p.Ksv * bp.rated_current
        pp[_DPT] = bp.transition_pressure
        pp[_WSV] = p.omega_sv
        pp[_XISV] = p.xi_sv
        pp[_GCMD] = p.Ka / bp.rated_current
        pp[_AMP] = 1.0 if bp.amplifier_limit else inf
        pp[_XVMAX] = bp.spool_max if bp.spool_limit else inf
        pp[_FC] = bp.coulomb_force
        pp[_FS] = bp.static_force
        pp[_VS] = 1.0 / bp.stribeck_velocity
        pp[_VT] = 1.0 / bp.smoothing_velocity
        pp[_STROKE] = p.stroke if bp.end_stops else inf
        pp[_F_VALVE] = float(bp.valve_dynamics)
        pp[_F_SPOOL] = float(bp.spool_limit)
        pp[_F_ORIFICE] = float(bp.orifice)
        pp[_F_LEAK] = float(bp.leakage)
        pp[_F_FRICTION] = float(bp.friction)
        pp[_F_STOPS] = float(bp.end_stops)
        pp[_F_PLIM] = float(bp.pressure_limits)
        pp[_LMAX] = self.stiffness(1, 1.0)["h_lambda_max"]  # h = 1 s: the largest lambda
        pp[_V02] = self.V02
        pp[_LAP] = bp.spool_lap
        pp[_F_LAP] = float(bp.spool_lap != 0.0)
        pp[_FRATIO] = bp.friction_asymmetry
        pp[_AIR] = bp.air_fraction / (1.0 - bp.air_fraction)
        pp[_INV_N] = 1.0 / bp.polytropic_index
        pp[_PATM] = bp.atmospheric_pressure
        pp[_LOG_PATM] = math.log(bp.atmospheric_pressure)
        pp[_F_AIR] = float(bp.air_fraction > 0.0)
        pp[_SGAIN] = bp.supply_drop / (p.Ksv * bp.rated_current)
        pp[_INV_TAU] = 1.0 / bp.supply_time_constant
        pp[_F_SUPPLY] = float(bp.supply_drop > 0.0)
        pp[_SRATE] = bp.spool_rate_limit if bp.spool_rate_limit > 0.0 else inf
        pp[_F_RATE] = float(bp.spool_rate_limit > 0.0)
        return dict(zip(BENCH_LAYOUT.names, pp))

    def derivatives(self, x: np.ndarray, u: float, load: float = 0.0) -> np.ndarray:
        """Right-hand side ``x'`` at state ``x`` with command ``u`` [V] and load [N].

        The same compiled function RK4 integrates (``bench_rhs``); for use with
        external integrators and for linearisation.
        """
        x = np.ascontiguousarray(x, dtype=np.float64)
        dx = np.empty(7)
        bench_rhs(self.pack(self.params, 0.0), x, float(u), float(load), dx)
        return dx

    def step(self, x: np.ndarray, u: float, ts: float, *, load: float = 0.0,
             substeps: int | None = None) -> np.ndarray:
        """A copy of ``x`` advanced over one period ``ts`` with ``u`` held, by RK4 with ``substeps``
        (the loop's ``integrator="rk4"``; ``bench_adaptive.replay`` steps ``"dp54"``)."""
        nsub = self.default_substeps if substeps is None else int(substeps)
        return np.array(bench_step(self.pack(self.params, ts), self._state(x), float(u), float(load),
                                   float(ts), nsub))

    def acceleration(self, x: np.ndarray, load: float = 0.0) -> float:
        """Piston acceleration [m/s^2] from the force balance (with the stops)."""
        return float(bench_mech(self.pack(self.params, 0.0), self._state(x), float(load))[2])

    def _state(self, x: np.ndarray) -> tuple[float, ...]:
        """``x`` as the compiled kernels' state tuple (7 floats)."""
        x = np.asarray(x, dtype=np.float64)
        if x.shape != (7,):
            raise ValueError(f"x: the bench state has 7 entries ({', '.join(self.state_names)}), got shape {x.shape}")
        return tuple(float(v) for v in x)

    def replace(self, **bench_changes: Any) -> "BenchPlant":
        """A copy with some ``BenchParameters`` fields changed."""
        return replace(self, bench=replace(self.bench, **bench_changes))

    def to_dict(self) -> dict:
        """``{"kind": "bench", "parameters": {...}, "bench": {...}}``."""
        return {"kind": self.name, "parameters": self.params.to_dict(), "bench": self.bench.to_dict()}

    @classmethod
    def from_dict(cls, data: dict, *, source: str = "plant") -> "BenchPlant":
        """Inverse of ``to_dict``; unknown keys raise ``ValueError``."""
        unknown = sorted(set(data) - {"kind", "parameters", "bench"})
        if unknown:
            raise ValueError(f"{source}: unknown key(s) {', '.join(unknown)}")
        return cls(
            SystemParameters.from_dict(data.get("parameters", {}), source=f"{source}.parameters"),
            BenchParameters.from_dict(data.get("bench", {}), source=f"{source}.bench"),
        )


# ======================================================================== compiled

@njit(cache=True, inline="always")
def _rk4(q, x0, x1, x2, x3, x4, x5, x6, xc, load, h):
    """One classic Runge-Kutta step of length ``h`` on the scalar state."""
    a0, a1, a2, a3, a4, a5, a6 = _derivs(q, x0, x1, x2, x3, x4, x5, x6, xc, load)
    hh = 0.5 * h
    b0, b1, b2, b3, b4, b5, b6 = _derivs(q, x0 + hh * a0, x1 + hh * a1, x2 + hh * a2, x3 + hh * a3,
                                         x4 + hh * a4, x5 + hh * a5, x6 + hh * a6, xc, load)
    c0, c1, c2, c3, c4, c5, c6 = _derivs(q, x0 + hh * b0, x1 + hh * b1, x2 + hh * b2, x3 + hh * b3,
                                         x4 + hh * b4, x5 + hh * b5, x6 + hh * b6, xc, load)
    d0, d1, d2, d3, d4, d5, d6 = _derivs(q, x0 + h * c0, x1 + h * c1, x2 + h * c2, x3 + h * c3,
                                         x4 + h * c4, x5 + h * c5, x6 + h * c6, xc, load)
    s = h / 6.0
    return (x0 + s * (a0 + 2.0 * (b0 + c0) + d0), x1 + s * (a1 + 2.0 * (b1 + c1) + d1),
            x2 + s * (a2 + 2.0 * (b2 + c2) + d2), x3 + s * (a3 + 2.0 * (b3 + c3) + d3),
            x4 + s * (a4 + 2.0 * (b4 + c4) + d4), x5 + s * (a5 + 2.0 * (b5 + c5) + d5),
            x6 + s * (a6 + 2.0 * (b6 + c6) + d6))


@njit(cache=True)
def _rk4_call(q, x0, x1, x2, x3, x4, x5, x6, xc, load, h):
    """``_rk4`` as a separately compiled function, for the rare split sub-steps at a contact
    (one more inlined copy of the four right-hand sides would cost about 8 s of compilation)."""
    return _rk4(q, x0, x1, x2, x3, x4, x5, x6, xc, load, h)


@njit(cache=True)
def bench_step(pp, x, u, load, ts, nsub):
    """The state tuple ``x`` advanced over ``ts`` by ``nsub`` RK4 sub-steps, ``u`` and ``load`` held.

    A sub-step in which the piston or the spool reaches its stop, or the spool
    its speed limit, is split at the contact (located by linear interpolation of the trial step): RK4 up
    to the contact, the inelastic impact (outward velocity set to zero), RK4
    over the rest. After every sub-step the state is projected onto the
    admissible set (stops, pressures in [0, Ps]).
    """
    q = _unpack(pp)
    xc = _spool_command(q, u)
    h = ts / nsub
    if h * q[_LMAX] > RK4_LIMIT:  # RK4 would be unstable: fail loudly (see stiffness)
        nan = math.nan
        return (nan, nan, nan, nan, nan, nan, nan)
    x0, x1, x2, x3, x4, x5, x6 = x
    if q[_F_VALVE] == 0.0:  # proportional valve: the spool follows the command
        x4 = xc
        x5 = 0.0
    stroke = q[_STROKE]
    xvmax = q[_XVMAX]
    vr = q[_SRATE]  # inf without a spool rate limit: never crossed
    for _ in range(nsub):
        n0, n1, n2, n3, n4, n5, n6 = _rk4(q, x0, x1, x2, x3, x4, x5, x6, xc, load, h)
        tp = _crossing(x0, n0, stroke)
        tv = _crossing(x4, n4, xvmax)
        theta = min(tp, tv)
        tr = _crossing(x5, n5, vr)
        if tr < theta:
            theta = tr
        if theta <= 1.0:  # contact inside the sub-step: split it there (rare: not inlined)
            m0, m1, m2, m3, m4, m5, m6 = _rk4_call(q, x0, x1, x2, x3, x4, x5, x6, xc, load, theta * h)
            m0, m1, m2, m3, m4, m5, m6 = _project(q, m0, m1, m2, m3, m4, m5, m6)
            if tp == theta:  # the impact: at the stop, outward velocity lost
                m0 = stroke if n0 > 0.0 else -stroke
                m1 = 0.0
            if tv == theta:
                m4 = xvmax if n4 > 0.0 else -xvmax
                m5 = 0.0
            elif tr == theta:  # the spool reaches its speed limit: exactly on it
                m5 = vr if n5 > 0.0 else -vr
            n0, n1, n2, n3, n4, n5, n6 = _rk4_call(q, m0, m1, m2, m3, m4, m5, m6, xc, load,
                                                   (1.0 - theta) * h)
        x0, x1, x2, x3, x4, x5, x6 = _project(q, n0, n1, n2, n3, n4, n5, n6)
    # Flush values that are physically zero: a state decaying towards 0 (the spool
    # under a held zero command: rate xi_sv omega_sv = 314 1/s) reaches subnormal
    # numbers within seconds, and subnormal arithmetic is 10-100x slower.
    return (_flush(x0), _flush(x1), _flush(x2), _flush(x3), _flush(x4), _flush(x5), _flush(x6))


@njit(cache=True, inline="always")
def _flush(v):
    """``v``, or 0 if it is smaller than ``_TINY`` in magnitude (NaN passes)."""
    return 0.0 if abs(v) < _TINY else v
