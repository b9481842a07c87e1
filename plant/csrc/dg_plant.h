/* The engine model's two hot loops in C: the gas path's step (plant/gaspath.py GasPath.step) and
 * the crank's integration over a step (plant/crank.py Crank.integrate). Every operation is the
 * Python's, in the same order, on IEEE doubles: built without floating-point contraction and with
 * pow and expm1 called from the C library that Python's float ** and math.expm1 call, so the
 * results are bit for bit the numpy and Python forms' (tests/plant/test_kernel.py). Anything that
 * is not finite (where Python would raise or numpy would warn) is not decided here: the function
 * returns PK_AGAIN and the caller runs the Python form, which gives its own answer or error. */
#ifndef DG_PLANT_H
#define DG_PLANT_H

#include <stdint.h>

#define PK_OK 0     /* done */
#define PK_STALL 1  /* the crank stalls in the step (integrate) */
#define PK_AGAIN 2  /* a value that is not finite: run the Python form */

/* The gas path's constants, in the order of GasPath._consts. */
typedef struct {
    double p0, k_im, k_em0, t_im, exh_heat, c_pi, omega_ref, comp_denom, k_loss, comp_work, exp_c, exp_t,
        turb_work, a_t, r_e, p0_sq, d2_lin, comp_slope, comp_dslope, root_lin, j_tc, c_b, w_ic_per_pa_rpm;
    double max_step_s, head_lin; /* MAX_STEP_S, HEAD_LIN */
} pk_gas;

/* GasPath.step: state[3] = (p_im Pa, p_em Pa, E_tc J) advanced by dt_s in place (left as it was
 * unless PK_OK). */
int pk_gas_step(const pk_gas *g, double *state, double dt_s, double speed_rpm, double fuel_kg_s,
                double burned_kg_s);

/* The crank's shaft and grid constants. */
typedef struct {
    double half, k_e, e_stall, rpm_per_rad_s, starter_torque, starter_free;
} pk_crank;

/* Crank.integrate: a step of `length` grid points of an n_cyl engine. trace_dv: every cylinder's
 * p dV/dtheta (n_cyl x grid, row-major); flat: the step's grid indices into it (n_cyl x
 * (length + 1)); g_im, g_em, dv_sum_p0: the step's manifold weights and p0 dV sum (length + 1).
 * Out (length + 1 each): times, speed, energy, m_ip. */
int pk_crank_integrate(const pk_crank *k, const double *trace_dv, const int64_t *flat, const double *g_im,
                       const double *g_em, const double *dv_sum_p0, int n_cyl, int length, double p_im,
                       double p_em, double e0, double loss, double a2, double a1, double a0, double k_el,
                       int starter, double t_start, double *times, double *speed, double *energy, double *m_ip);

#endif
