"""Manifolds (eqs 3–6) and a compact physical turbocharger, shared by both engine models.

States: intake manifold pressure p_im, exhaust manifold pressure p_em (Pa) and the kinetic
energy of the turbocharger rotor E_tc (J). Inputs: engine speed and fuel mass flow.

* Cylinder flows: W_ic = eta_v p_im V_d n / (120 R_i T_im) (eq 5), W_ec = W_ic + W_f (eq 6).
* Exhaust temperature: T_em = T_im + f_exh q_LHV W_f / (c_p,e W_ec), the cylinder outlet
  temperature of the paper's eq (4).
* Compressor, on a speed line with pressure rise quadratic in speed and falling with flow:
  pi = 1 + (pi_max(N) - 1)(1 - (W/W_cap(N))^2) - k_loss W^2, pi_max - 1 = c_pi (N/N_ref)^2,
  W_cap = W_ref N/N_ref. Solved for W given pi = p_im/p_amb. At N = 0 it is a plain
  restriction, so the engine can breathe while cranking.
* Turbine: nozzle flow W_t = A_t sqrt(p_em^2 - p_amb^2) / sqrt(R_e T_em), isentropic power with
  a constant efficiency.
* Shaft: dE_tc/dt = P_t - P_c - c_b omega^2.

Integrated by exponential Euler on the diagonal of the Jacobian (exact for each state's own
linear dynamics, so a step of a whole firing interval is stable even at low speed), in
sub-steps of at most ``MAX_STEP_S``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from .kernel import kernel
from .params import EngineParams

MAX_STEP_S = 0.015
HEAD_LIN = 0.002  # compressor head (fraction of p_amb) below which its flow is continued linearly
TURBINE_LIN = 0.05  # turbine: sqrt(p_em^2 - p_amb^2) continued linearly below this x p_amb


@dataclass(slots=True)
class GasState:
    """Gas-path state: manifold pressures (Pa) and turbocharger rotor energy (J)."""

    p_im_pa: float
    p_em_pa: float
    e_tc_j: float

    def copy(self) -> "GasState":
        return GasState(self.p_im_pa, self.p_em_pa, self.e_tc_j)


def _phi(z: float) -> float:
    """(e^z - 1)/z, the exponential-Euler weight."""
    if abs(z) < 1e-6:
        return 1.0 + 0.5 * z
    return math.expm1(z) / z


class GasPath:
    """Manifolds and turbocharger of one engine."""

    def __init__(self, params: EngineParams):
        m, t = params.manifolds, params.turbo
        self.params = params
        self.p0 = m.p_ambient_pa
        self.t_im = m.t_intake_k
        self.k_im = m.r_air_j_per_kg_k * m.t_intake_k / m.v_intake_m3
        self.k_em = m.r_exhaust_j_per_kg_k / m.v_exhaust_m3
        self.w_ic_per_pa_rpm = (
            m.volumetric_efficiency * params.geometry.displacement_m3 / (120.0 * m.r_air_j_per_kg_k * m.t_intake_k)
        )
        self.exh_heat = m.exhaust_heat_fraction * params.combustion.q_lhv_j_per_kg / t.cp_exhaust_j_per_kg_k
        self.r_e = m.r_exhaust_j_per_kg_k
        self.comp_denom = t.pressure_coeff / t.flow_ref_kg_s**2 + m.intake_loss_coeff
        self.omega_ref = t.speed_ref_rpm * math.pi / 30.0
        self.c_pi = t.pressure_coeff
        self.k_loss = m.intake_loss_coeff
        self.comp_work = t.cp_air_j_per_kg_k * m.t_ambient_k / t.compressor_efficiency
        self.exp_c = (t.gamma_air - 1.0) / t.gamma_air
        self.exp_t = (t.gamma_exhaust - 1.0) / t.gamma_exhaust
        self.turb_work = t.cp_exhaust_j_per_kg_k * t.turbine_efficiency
        self.a_t = t.turbine_area_m2
        self.j_tc = t.inertia_kg_m2
        self.c_b = t.bearing_loss_coeff
        # constants of the linear continuations (the same expressions as in compressor and turbine)
        self._comp_slope = 1.0 / math.sqrt(HEAD_LIN * self.comp_denom)
        self._comp_dslope = -self._comp_slope / self.p0
        self._turb_d2_lin = (TURBINE_LIN * self.p0) ** 2
        self._turb_root_lin = math.sqrt(self._turb_d2_lin)
        self._p0_sq = self.p0 * self.p0
        self._consts = (self.p0, self.k_im, self.k_em, self.t_im, self.exh_heat, self.c_pi, self.omega_ref,
                        self.comp_denom, self.k_loss, self.comp_work, self.exp_c, self.exp_t, self.turb_work, self.a_t,
                        self.r_e, self._p0_sq, self._turb_d2_lin, self._comp_slope, self._comp_dslope,
                        self._turb_root_lin, self.j_tc, self.c_b, self.w_ic_per_pa_rpm)
        self._attach_kernel()

    def _attach_kernel(self) -> None:
        """The compiled step (:mod:`plant.kernel`) with this gas path's constants; ``_kstep`` None:
        the Python form."""
        self._kstep = None
        k = kernel()
        if k is not None:
            self._kconsts = k.ffi.new("pk_gas *", (*self._consts, MAX_STEP_S, HEAD_LIN))
            self._kstate = k.ffi.new("double[3]")
            self._kstep = k.lib.pk_gas_step

    def __getstate__(self) -> dict:  # copies and pickles: the kernel's pointers are made again
        return {k: v for k, v in self.__dict__.items() if k not in ("_kstep", "_kconsts", "_kstate")}

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        self._attach_kernel()

    # --- algebraic relations -------------------------------------------------------------
    def cylinder_air_flow(self, p_im_pa: float, speed_rpm: float) -> float:
        """W_ic of eq (5), kg/s."""
        return self.w_ic_per_pa_rpm * p_im_pa * speed_rpm

    def trapped_air_kg(self, p_ivc_pa: float) -> float:
        """Air trapped in one cylinder per cycle at inlet pressure ``p_ivc_pa`` (eq 5 per cycle)."""
        g = self.params.geometry
        return self.w_ic_per_pa_rpm * 120.0 / g.cylinders * p_ivc_pa

    def exhaust_temperature(self, w_air: float, w_fuel: float, w_burned: float | None = None) -> float:
        """Cylinder outlet temperature (K): the inlet temperature plus the exhaust share of the
        heat of the fuel that burned (``w_burned``, default all of ``w_fuel``)."""
        w_ec = w_air + w_fuel
        burned = w_fuel if w_burned is None else w_burned
        return self.t_im + (self.exh_heat * burned / w_ec if w_ec > 1e-9 else 0.0)

    def turbo_speed_rpm(self, e_tc_j: float) -> float:
        return math.sqrt(2.0 * max(e_tc_j, 0.0) / self.j_tc) * 30.0 / math.pi

    def compressor(self, p_im: float, omega_tc: float) -> tuple[float, float, float]:
        """Compressor mass flow (kg/s), power (W) and d(flow)/d(p_im) at rotor speed ``omega_tc``.

        On the speed line the flow is sqrt(head / k); below a small head (and for the backflow
        of a compressor pushed past its pressure limit) it continues linearly, so that the flow
        and its derivative stay continuous and the implicit step sees the true stiffness.
        """
        pi_max = 1.0 + self.c_pi * (omega_tc / self.omega_ref) ** 2
        head = pi_max - p_im / self.p0
        if head >= HEAD_LIN:
            w = math.sqrt(head / self.comp_denom)
            dw_dp = -1.0 / (2.0 * w * self.comp_denom * self.p0)
        else:
            slope = 1.0 / math.sqrt(HEAD_LIN * self.comp_denom)
            w = head * slope
            dw_dp = -slope / self.p0
        pi_c = p_im / self.p0 + self.k_loss * w * w
        power = w * self.comp_work * (pi_c**self.exp_c - 1.0) if (pi_c > 1.0 and w > 0.0) else 0.0
        return w, power, dw_dp

    def turbine(self, p_em: float, t_em: float) -> tuple[float, float, float]:
        """Turbine mass flow (kg/s), power (W) and d(flow)/d(p_em).

        Nozzle flow ~ sqrt(p_em² − p_amb²), continued linearly near p_em = p_amb (and for
        backflow) for the same reason as the compressor's.
        """
        d2 = p_em * p_em - self.p0 * self.p0
        rt = math.sqrt(self.r_e * t_em)
        d2_lin = (TURBINE_LIN * self.p0) ** 2
        if d2 >= d2_lin:
            root = math.sqrt(d2)
            w = self.a_t * root / rt
            dw_dp = self.a_t * p_em / (rt * root)
        else:
            slope = self.a_t / (rt * math.sqrt(d2_lin))
            w = slope * d2
            dw_dp = 2.0 * slope * p_em
        power = w * self.turb_work * t_em * (1.0 - (self.p0 / p_em) ** self.exp_t) if d2 > 0.0 else 0.0
        return w, power, dw_dp

    # --- dynamics --------------------------------------------------------------------------
    def step(self, s: GasState, dt_s: float, speed_rpm: float, fuel_kg_s: float,
             burned_kg_s: float | None = None) -> GasState:
        """Advance the gas path by ``dt_s`` at constant engine speed and fuel flow.

        ``burned_kg_s`` is the part of the fuel that released its heat (default: all of it);
        only that heats the exhaust.

        The hot path of the engine model (one call per step): :meth:`compressor`,
        :meth:`turbine` and the exponential-Euler weight are written out here, operation for
        operation the same (a test checks the result bit for bit against them); the constants are
        read once, at construction (``_consts``). The compiled kernel (:mod:`plant.kernel`) is the
        same arithmetic bit for bit; where it meets a value that is not finite this form runs.
        """
        kstep = self._kstep
        if kstep is not None:
            st = self._kstate
            st[0], st[1], st[2] = s.p_im_pa, s.p_em_pa, s.e_tc_j
            if not kstep(self._kconsts, st, dt_s, speed_rpm, fuel_kg_s,
                         fuel_kg_s if burned_kg_s is None else burned_kg_s):
                return GasState(st[0], st[1], st[2])
        (p0, k_im, k_em0, t_im, exh_heat, c_pi, omega_ref, comp_denom, k_loss, comp_work, exp_c, exp_t, turb_work,
         a_t, r_e, p0_sq, d2_lin, comp_slope, comp_dslope, root_lin, j_tc, c_b, w_ic_per_pa_rpm) = self._consts
        n_sub = max(1, math.ceil(dt_s / MAX_STEP_S - 1e-9))
        h = dt_s / n_sub
        p_im, p_em, e_tc = s.p_im_pa, s.p_em_pa, s.e_tc_j
        w_ic_k = w_ic_per_pa_rpm * speed_rpm
        burned = fuel_kg_s if burned_kg_s is None else burned_kg_s
        floor = 0.2 * p0
        j_e = -2.0 * c_b / j_tc
        sqrt, expm1 = math.sqrt, math.expm1
        z = j_e * h
        phi_e = 1.0 + 0.5 * z if -1e-6 < z < 1e-6 else expm1(z) / z  # _phi(j_e * h)
        h_k_im = h * k_im  # (h * k_im) * (w_c - w_ic) * phi, left to right
        for _ in range(n_sub):
            omega = sqrt(2.0 * e_tc / j_tc) if e_tc > 0.0 else 0.0
            # the compressor (self.compressor)
            pi_max = 1.0 + c_pi * (omega / omega_ref) ** 2
            p_ratio = p_im / p0
            head = pi_max - p_ratio
            if head >= HEAD_LIN:
                w_c = sqrt(head / comp_denom)
                dwc = -1.0 / (2.0 * w_c * comp_denom * p0)
            else:
                w_c = head * comp_slope
                dwc = comp_dslope
            pi_c = p_ratio + k_loss * w_c * w_c
            p_c = w_c * comp_work * (pi_c**exp_c - 1.0) if (pi_c > 1.0 and w_c > 0.0) else 0.0
            w_ic = w_ic_k * p_im  # eq (5)
            w_ec = w_ic + fuel_kg_s  # eq (6)
            t_em = t_im + (exh_heat * burned / w_ec if w_ec > 1e-9 else 0.0)
            # the turbine (self.turbine)
            d2 = p_em * p_em - p0_sq
            rt = sqrt(r_e * t_em)
            if d2 >= d2_lin:
                root = sqrt(d2)
                w_t = a_t * root / rt
                dwt = a_t * p_em / (rt * root)
            else:
                slope = a_t / (rt * root_lin)
                w_t = slope * d2
                dwt = 2.0 * slope * p_em
            p_t = w_t * turb_work * t_em * (1.0 - (p0 / p_em) ** exp_t) if d2 > 0.0 else 0.0
            k_em = k_em0 * t_em
            # exponential Euler on the diagonal of the Jacobian (_phi written out)
            z = k_im * (dwc - w_ic_k) * h
            phi = 1.0 + 0.5 * z if -1e-6 < z < 1e-6 else expm1(z) / z  # abs(z) < 1e-6
            x = p_im + h_k_im * (w_c - w_ic) * phi
            p_im = x if x > floor else floor
            z = -k_em * dwt * h
            phi = 1.0 + 0.5 * z if -1e-6 < z < 1e-6 else expm1(z) / z  # abs(z) < 1e-6
            x = p_em + h * k_em * (w_ec - w_t) * phi
            p_em = x if x > floor else floor
            x = e_tc + h * (p_t - p_c + j_e * e_tc) * phi_e
            e_tc = x if x > 0.0 else 0.0
        return GasState(p_im, p_em, e_tc)

    def steady_state(
        self, speed_rpm: float, fuel_kg_s: float, *, settle_s: float = 30.0, start: GasState | None = None
    ) -> GasState:
        """The gas-path equilibrium at constant speed and fuel flow (integrated for ``settle_s``).

        Every engine starts from one (a few ms of stepping): the answers are kept by the engine
        parameters and the arguments, values and types (``_STEADY``, bounded), and a copy given."""
        key = (self.params, _typed(speed_rpm), _typed(fuel_kg_s), _typed(settle_s),
               None if start is None else tuple(_typed(v) for v in (start.p_im_pa, start.p_em_pa, start.e_tc_j)))
        try:
            hit = _STEADY.get(key)
        except TypeError:  # parameters that do not hash (built by hand with lists): not kept
            key, hit = None, None
        if hit is None:
            s = start.copy() if start is not None else GasState(self.p0, self.p0,
                                                                0.5 * self.j_tc * (0.3 * self.omega_ref) ** 2)
            t = 0.0
            while t < settle_s:
                s = self.step(s, 0.05, speed_rpm, fuel_kg_s)
                t += 0.05
            hit = s
            if key is not None:
                if len(_STEADY) >= MAX_STEADY:
                    _STEADY.clear()
                _STEADY[key] = s
        return hit.copy()


MAX_STEADY = 256
_STEADY: dict[tuple, GasState] = {}


def _typed(v) -> tuple:
    """A cache key part that tells 1200.0 from np.float64(1200.0) (equal, and hashed alike)."""
    return (type(v), v)
