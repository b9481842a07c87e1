/* See dg_plant.h. Each block names the Python line it is; change both together (the test compares
 * them over wide random states and the closed loop's record digests pin the whole). */
#include "dg_plant.h"

#include <math.h>

/* (e^z - 1)/z as the step writes _phi out: 1 + z/2 near zero. */
static double phi_of(double z) { return (-1e-6 < z && z < 1e-6) ? 1.0 + 0.5 * z : expm1(z) / z; }

int pk_gas_step(const pk_gas *g, double *state, double dt_s, double speed_rpm, double fuel_kg_s,
                double burned_kg_s)
{
    /* n_sub = max(1, math.ceil(dt_s / MAX_STEP_S - 1e-9)); h = dt_s / n_sub */
    double q = dt_s / g->max_step_s - 1e-9;
    if (!(isfinite(q) && q < 1e9)) return PK_AGAIN;
    double c = ceil(q);
    long n_sub = c < 1.0 ? 1 : (long)c;
    double h = dt_s / (double)n_sub;
    double p_im = state[0], p_em = state[1], e_tc = state[2];
    double w_ic_k = g->w_ic_per_pa_rpm * speed_rpm;
    double floor_pa = 0.2 * g->p0;
    double j_e = -2.0 * g->c_b / g->j_tc;
    double phi_e = phi_of(j_e * h);
    double h_k_im = h * g->k_im;
    double check = w_ic_k + h + phi_e + h_k_im + burned_kg_s + fuel_kg_s + p_im + p_em + e_tc;
    for (long i = 0; i < n_sub; i++) {
        double omega = e_tc > 0.0 ? sqrt(2.0 * e_tc / g->j_tc) : 0.0;
        /* the compressor */
        double pi_max = 1.0 + g->c_pi * pow(omega / g->omega_ref, 2.0);
        double p_ratio = p_im / g->p0;
        double head = pi_max - p_ratio;
        double w_c, dwc;
        if (head >= g->head_lin) {
            w_c = sqrt(head / g->comp_denom);
            dwc = -1.0 / (2.0 * w_c * g->comp_denom * g->p0);
        } else {
            w_c = head * g->comp_slope;
            dwc = g->comp_dslope;
        }
        double pi_c = p_ratio + g->k_loss * w_c * w_c;
        double p_c = (pi_c > 1.0 && w_c > 0.0) ? w_c * g->comp_work * (pow(pi_c, g->exp_c) - 1.0) : 0.0;
        double w_ic = w_ic_k * p_im;    /* eq (5) */
        double w_ec = w_ic + fuel_kg_s; /* eq (6) */
        double t_em = g->t_im + (w_ec > 1e-9 ? g->exh_heat * burned_kg_s / w_ec : 0.0);
        /* the turbine */
        double d2 = p_em * p_em - g->p0_sq;
        double rt = sqrt(g->r_e * t_em);
        double w_t, dwt;
        if (d2 >= g->d2_lin) {
            double root = sqrt(d2);
            w_t = g->a_t * root / rt;
            dwt = g->a_t * p_em / (rt * root);
        } else {
            double slope = g->a_t / (rt * g->root_lin);
            w_t = slope * d2;
            dwt = 2.0 * slope * p_em;
        }
        double p_t = d2 > 0.0 ? w_t * g->turb_work * t_em * (1.0 - pow(g->p0 / p_em, g->exp_t)) : 0.0;
        double k_em = g->k_em0 * t_em;
        /* exponential Euler on the diagonal of the Jacobian */
        double phi_i = phi_of(g->k_im * (dwc - w_ic_k) * h);
        double x = p_im + h_k_im * (w_c - w_ic) * phi_i;
        double phi_x = phi_of(-k_em * dwt * h);
        double y = p_em + h * k_em * (w_ec - w_t) * phi_x;
        double z = e_tc + h * (p_t - p_c + j_e * e_tc) * phi_e;
        /* a value that is not finite (Python raises in sqrt, pow, expm1 or a division, or carries an
           inf): the Python form decides. The sum of finite values may overflow: then it decides too. */
        check += omega + pi_max + w_c + dwc + p_c + t_em + rt + w_t + dwt + p_t + k_em + phi_i + phi_x + x + y + z;
        if (!isfinite(check)) return PK_AGAIN;
        check = 0.0;
        p_im = x > floor_pa ? x : floor_pa;
        p_em = y > floor_pa ? y : floor_pa;
        e_tc = z > 0.0 ? z : 0.0;
    }
    if (!isfinite(check)) return PK_AGAIN;
    state[0] = p_im;
    state[1] = p_em;
    state[2] = e_tc;
    return PK_OK;
}

/* energy[1:] = accumulate(net[1:] + net[:-1]) * half + e0 (energy[0] = e0 set by the caller) */
static void cumulate(const double *net, int length, double half, double start, double *out)
{
    double acc = 0.0;
    for (int j = 1; j <= length; j++) {
        double y = net[j] + net[j - 1];
        acc = j == 1 ? y : acc + y;
        out[j] = acc * half + start;
    }
}

static int above(const double *e, int n, double e_stall)
{
    for (int j = 0; j < n; j++)
        if (!(e[j] > e_stall)) return 0; /* min(energy) > e_stall, a NaN fails */
    return 1;
}

int pk_crank_integrate(const pk_crank *k, const double *trace_dv, const int64_t *flat, const double *g_im,
                       const double *g_em, const double *dv_sum_p0, int n_cyl, int length, double p_im,
                       double p_em, double e0, double loss, double a2, double a1, double a0, double k_el,
                       int starter, double t_start, double *times, double *speed, double *energy, double *m_ip)
{
    int n = length + 1;
    double check = 0.0;
    /* m_ip = the stack's sum over its first axis: the cylinders in order, p_im g_im, p_em g_em,
       -dv_sum_p0 (numpy reduces the first axis row by row); net = m_ip - loss into `times` */
    for (int j = 0; j < n; j++) {
        double acc = trace_dv[flat[j]];
        for (int c = 1; c < n_cyl; c++) acc += trace_dv[flat[(int64_t)c * n + j]];
        acc += g_im[j] * p_im;
        acc += g_em[j] * p_em;
        acc += -dv_sum_p0[j];
        m_ip[j] = acc;
        times[j] = acc - loss;
        check += acc;
    }
    if (!isfinite(check)) return PK_AGAIN;
    energy[0] = e0;
    cumulate(times, length, k->half, e0, energy);
    if (above(energy, n, k->e_stall)) {
        /* the corrector: the losses along the predicted speed */
        for (int j = 0; j < n; j++) {
            double v = sqrt(energy[j] * k->k_e);
            double net = m_ip[j] - a0;
            net -= (a2 * v + a1) * v;
            if (starter) {
                double r = 1.0 - v / k->starter_free;
                net += k->starter_torque * (r > 0.0 ? r : 0.0);
            }
            if (k_el != 0.0) net -= k_el / v;
            times[j] = net;
            check += net;
        }
        if (!isfinite(check)) return PK_AGAIN;
        cumulate(times, length, k->half, e0, energy);
    }
    if (!above(energy, n, k->e_stall)) {
        for (int j = 0; j < n; j++) check += energy[j];
        return isfinite(check) ? PK_STALL : PK_AGAIN;
    }
    for (int j = 0; j < n; j++) speed[j] = sqrt(energy[j] * k->k_e);
    /* times[1:] = accumulate(inv_w[1:] + inv_w[:-1]) * half + t_start, inv_w = RPM_PER_RAD_S / speed */
    double prev = k->rpm_per_rad_s / speed[0], acc = 0.0;
    times[0] = t_start;
    for (int j = 1; j < n; j++) {
        double w = k->rpm_per_rad_s / speed[j];
        double y = w + prev;
        acc = j == 1 ? y : acc + y;
        times[j] = acc * k->half + t_start;
        prev = w;
    }
    check += times[length] + speed[length] + prev;
    return isfinite(check) ? PK_OK : PK_AGAIN;
}
