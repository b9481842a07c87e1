"""One cylinder's working cycle on a crank-angle grid: kinematics and the five-stage pressure model.

Angles here are cylinder-local: ``phi`` in degrees after that cylinder's firing TDC, 0..720.
Tables are indexed by ``psi``, the grid index counted from inlet-valve closing (IVC), so that
the closed part of the cycle (compression, combustion and expansion, IVC → EVO) is one
contiguous run ``psi in [0, psi_evo]``.

The pressure of every stage is linear in four quantities: the pressure at IVC (= p_im, eq 3),
the exhaust manifold pressure p_em (eq 4), the heat released Q = eta_t m_f q_LHV (eqs 9–11) and
the ambient pressure. That is what makes the model fast (the unit traces are tables) and what
lets the classic mean-value model use exactly the same cycle work (:meth:`CycleTables.work_coeffs`).

Combustion and expansion (eqs 9, 11, 12) use the first law of a closed single zone with an
effective polytropic index k (heat transfer lumped into k and eta_t)::

    dp/dphi = ((k - 1) dQ/dphi - k p dV/dphi) / V   ⇔   d(p V^k)/dphi = (k - 1) V^(k-1) dQ/dphi

so ``p V^k = p_soc V_soc^k + (k-1) Q ∫ V^(k-1) dx`` with the single-Wiebe burnt fraction x (eq 11):
a cumulative sum, no time stepping.
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np

from .params import EngineParams, Geometry, ParameterError


def crank_slider(geometry: Geometry, phi_deg: np.ndarray | float) -> tuple[np.ndarray, np.ndarray]:
    """Cylinder volume and its derivative from the crank-slider kinematics.

    Parameters
    ----------
    geometry : Geometry
    phi_deg : array_like
        crank angle after the cylinder's TDC, degrees.

    Returns
    -------
    volume_m3, dvolume_m3_per_rad : ndarray
        V(phi) and dV/dphi (per radian of crank), same shape as ``phi_deg``.
    """
    r, l_rod = geometry.crank_radius_m, geometry.conrod_m
    a_p = geometry.piston_area_m2
    phi = np.radians(phi_deg)
    s, c = np.sin(phi), np.cos(phi)
    root = np.sqrt(l_rod**2 - (r * s) ** 2)
    x = r + l_rod - r * c - root  # piston travel from TDC
    vol = geometry.clearance_m3 + a_p * x
    dvol = a_p * r * s * (1.0 + r * c / root)
    return vol, dvol


def compound_torque_eq2(geometry: Geometry, phi_deg: np.ndarray, p_gauge_pa: np.ndarray) -> np.ndarray:
    """Torque of one cylinder by the paper's eq (2): pi sin(phi+theta) / (4 cos phi) r d^2 p.

    Here the paper's theta is the crank angle and its phi the connecting-rod angle
    (sin(rod) = r/l sin(crank)). Equal to ``p * dV/dphi`` (see the tests).
    """
    r, l_rod, d = geometry.crank_radius_m, geometry.conrod_m, geometry.bore_m
    theta = np.radians(phi_deg)
    rod = np.arcsin(r / l_rod * np.sin(theta))
    return math.pi * np.sin(rod + theta) / (4.0 * np.cos(rod)) * r * d**2 * p_gauge_pa


class CycleTables:
    """Crank-angle tables of one cylinder's cycle at a given resolution.

    Parameters
    ----------
    params : EngineParams
    resolution_deg : float
        grid step; 720 / resolution_deg must be an integer and the valve events must fall on
        the grid.
    """

    def __init__(self, params: EngineParams, resolution_deg: float):
        if not (0.05 <= resolution_deg <= 6.0):
            raise ParameterError(f"resolution_deg = {resolution_deg!r} out of range; allowed [0.05, 6]")
        n = 720.0 / resolution_deg
        if abs(n - round(n)) > 1e-9 or abs(120.0 / resolution_deg - round(120.0 / resolution_deg)) > 1e-9:
            raise ParameterError(
                f"resolution_deg = {resolution_deg!r} must divide 120 deg exactly (e.g. 0.25, 0.5, 1, 2)"
            )
        self.params = params
        self.res_deg = float(resolution_deg)
        self.res_rad = math.radians(resolution_deg)
        self.n = int(round(n))
        v = params.valves
        for name in ("evo_deg", "ivo_deg", "evc_deg", "ivc_deg", "blowdown_deg"):
            q = getattr(v, name) / resolution_deg
            if abs(q - round(q)) > 1e-9:
                raise ParameterError(
                    f"valves.{name} = {getattr(v, name):g} is not on the {resolution_deg:g} deg grid; "
                    "choose a resolution that divides it"
                )
        self.ivc_deg = v.ivc_deg
        self.psi_evo = self._psi_index(v.evo_deg)
        self.phi_deg = (v.ivc_deg + np.arange(self.n) * resolution_deg) % 720.0
        self.volume, self.dvolume = crank_slider(params.geometry, self.phi_deg)
        self.v_ivc = float(self.volume[0])
        self._build_gas_exchange_weights()
        self._kc = params.combustion.polytropic_compression
        self._ke = params.combustion.polytropic_expansion
        closed = slice(0, self.psi_evo + 1)
        self._vc = self.volume[closed]
        self._ratio_c = (self.v_ivc / self._vc) ** self._kc  # eq (7) with p_ivc = 1
        self._vpow_e = self._vc ** (-self._ke)
        self._vpow_e1 = self._vc ** (self._ke - 1.0)
        # motored cycle: compression to TDC, expansion after it with the expansion index
        psi_tdc = self._psi_index(0.0)
        mot = self._ratio_c.copy()
        p_tdc = mot[psi_tdc]
        mot[psi_tdc:] = p_tdc * (self._vc[psi_tdc] ** self._ke) * self._vpow_e[psi_tdc:]
        self.motored_unit = mot

    def _psi_index(self, phi_deg: float) -> int:
        return int(round(((phi_deg - self.ivc_deg) % 720.0) / self.res_deg)) % self.n

    def psi_of(self, phi_deg: float) -> float:
        """Continuous grid position (in grid steps after IVC) of a cylinder-local angle."""
        return ((phi_deg - self.ivc_deg) % 720.0) / self.res_deg

    def _build_gas_exchange_weights(self) -> None:
        """Weights of p_im, p_em and p_evo over the open part of the cycle (stages 1, 4, 5)."""
        v = self.params.valves
        phi = self.phi_deg
        w_im = np.zeros(self.n)
        w_em = np.zeros(self.n)
        w_evo = np.zeros(self.n)
        # exhaust stage: blowdown from p(EVO) to p_em, then p_em (eq 4)
        bd = (phi >= v.evo_deg) & (phi < v.evo_deg + v.blowdown_deg)
        s = 0.5 * (1.0 - np.cos(np.pi * (phi[bd] - v.evo_deg) / v.blowdown_deg))
        w_evo[bd] = 1.0 - s
        w_em[bd] = s
        ex = (phi >= v.evo_deg + v.blowdown_deg) & (phi < v.ivo_deg)
        w_em[ex] = 1.0
        # scavenging: cosine interpolation from p_em to p_im while both valves are open
        sc = (phi >= v.ivo_deg) & (phi < v.evc_deg)
        s = 0.5 * (1.0 - np.cos(np.pi * (phi[sc] - v.ivo_deg) / (v.evc_deg - v.ivo_deg)))
        w_em[sc] = 1.0 - s
        w_im[sc] = s
        # intake: p_im (eq 3)
        it = (phi >= v.evc_deg) & (phi < v.ivc_deg)
        w_im[it] = 1.0
        self.w_im, self.w_em, self.w_evo = w_im, w_em, w_evo
        # blowdown run right after EVO: psi in [psi_evo, psi_bd_end), weight of p(EVO) there
        self.psi_bd_end = self.psi_evo + int(round(v.blowdown_deg / self.res_deg))
        self.blowdown_weight = w_evo[self.psi_evo : self.psi_bd_end].copy()
        psi = np.arange(self.n)
        closed = psi < self.psi_evo
        # 0 intake, 1 compression, 2 combustion/expansion, 3 exhaust, 4 scavenging
        self.stage = np.select(
            [closed & (psi < self._psi_index(0.0)), closed, bd | ex, sc, it], [1, 2, 3, 4, 0], default=0
        )

    def soc_key(self, soc_deg: float) -> int:
        """Quantise a start of combustion to a tenth of a grid step (the cache key)."""
        return int(round(soc_deg / self.res_deg * 10.0))

    def fired_unit(self, soc_key: int) -> tuple[np.ndarray, np.ndarray]:
        """Closed-cycle pressure per unit p_ivc and per joule of heat released.

        Returns ``(r_unit, h_unit)`` over ``psi in [0, psi_evo]``: the pressure is
        ``p_ivc * r_unit + Q * h_unit`` (Pa, with Q in J). Cached by the SOC key.
        """
        return _fired_unit_cached(self, soc_key)

    def _fired_unit(self, soc_key: int) -> tuple[np.ndarray, np.ndarray]:
        c = self.params.combustion
        soc_deg = soc_key * self.res_deg / 10.0
        psi_soc = self.psi_of(soc_deg)
        if psi_soc >= self.psi_evo:
            # combustion would start after the exhaust valve opens: nothing burns in the cylinder
            return self.motored_unit, np.zeros_like(self.motored_unit)
        k = self._ke
        i0 = int(math.ceil(psi_soc - 1e-9))
        r_unit = self._ratio_c.copy()
        # pressure at the start of combustion, on the compression polytrope
        v_soc = float(np.interp(psi_soc, np.arange(self._vc.size), self._vc))
        p_soc = (self.v_ivc / v_soc) ** self._kc
        after = slice(i0, self.psi_evo + 1)
        r_unit[after] = p_soc * v_soc**k * self._vpow_e[after]
        # heat release: x(phi) single Wiebe, integrated as cumsum of V^(k-1) dx (trapezoid)
        t = np.maximum(np.concatenate(([psi_soc], np.arange(i0, self.psi_evo + 1))) - psi_soc, 0.0) * self.res_deg
        # eq (11), scaled to reach exactly 1 at the end of the duration (fuel still burning when
        # the exhaust valve opens is lost, as on a real engine with very late injection)
        tau = np.minimum(t / c.duration_deg, 1.0)
        x = -np.expm1(-c.wiebe_a * tau ** (c.wiebe_m + 1.0)) / -math.expm1(-c.wiebe_a)
        vp = np.concatenate(([v_soc ** (k - 1.0)], self._vpow_e1[after]))
        integ = np.cumsum(0.5 * (vp[1:] + vp[:-1]) * np.diff(x))
        h_unit = np.zeros_like(r_unit)
        h_unit[after] = (k - 1.0) * integ * self._vpow_e[after]
        return r_unit, h_unit

    def work_coeffs(self, soc_key: int) -> tuple[float, float, float]:
        """Cycle work ∫(p - p_amb) dV = c_im p_im + c_em p_em + c_q Q of one cylinder (J).

        Integrated on the same grid and from the same tables as the cylinder-by-cylinder model,
        so the classic MVEM (``plant.mvem``) has the same mean torque by construction.
        """
        return _work_coeffs_cached(self, soc_key)

    def _work_coeffs(self, soc_key: int) -> tuple[float, float, float]:
        r_unit, h_unit = self.fired_unit(soc_key)
        closed = np.zeros(self.n)
        closed[: self.psi_evo] = r_unit[:-1]
        heat = np.zeros(self.n)
        heat[: self.psi_evo] = h_unit[:-1]
        dv = self.dvolume * self.res_rad  # periodic integral: rectangle rule == trapezoid
        c_im = float(np.dot(closed + self.w_im + r_unit[-1] * self.w_evo, dv))
        c_em = float(np.dot(self.w_em, dv))
        c_q = float(np.dot(heat + h_unit[-1] * self.w_evo, dv))
        return c_im, c_em, c_q


@lru_cache(maxsize=16)
def shared_tables(params: EngineParams, resolution_deg: float) -> CycleTables:
    """The :class:`CycleTables` of ``params`` at ``resolution_deg``, one instance for every engine
    made with them (the tables are read only): a campaign's engines share them and their cached
    fired cycles (:meth:`CycleTables.fired_unit`) instead of each building its own."""
    return CycleTables(params, float(resolution_deg))


@lru_cache(maxsize=4096)
def _fired_unit_cached(tables: CycleTables, soc_key: int) -> tuple[np.ndarray, np.ndarray]:
    return tables._fired_unit(soc_key)


@lru_cache(maxsize=4096)
def _work_coeffs_cached(tables: CycleTables, soc_key: int) -> tuple[float, float, float]:
    return tables._work_coeffs(soc_key)


def ignition_delay_deg(params: EngineParams, speed_rpm: float) -> float:
    """Ignition delay in crank degrees at ``speed_rpm`` (a constant delay in ms)."""
    return params.combustion.ignition_delay_ms * 1e-3 * 6.0 * speed_rpm


def fuel_efficiency(params: EngineParams, speed_rpm: float, lam: float) -> float:
    """Fuel conversion efficiency eta_t of eq (10), from engine speed and air-fuel ratio."""
    c = params.combustion
    speed_factor = c.kt1 * speed_rpm**2 + c.kt2 * speed_rpm + c.kt3
    lam_factor = c.kt4 - c.kt5 * lam**c.kt6
    return max(0.0, speed_factor * lam_factor)
