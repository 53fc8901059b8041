/* Compiled plant and closed loop of the simulator (see _plant.h). */
#define _POSIX_C_SOURCE 199309L

#include "_plant.h"

#include <math.h>
#include <stddef.h>
#include <time.h>

/* Body-frame accelerations of one RK4 stage: d(v)/dt, d(q)/dt, d(omega)/dt (10 values),
 * for wrench (T, tx, ty, tz). The order of every operation is that of plant.py's
 * _make_float_stepper.deriv. */
static void deriv(const sysim_plant_t *c, const double y[10], const double w[4], double d[10])
{
    const double vx = y[0], vy = y[1], vz = y[2];
    const double qw = y[3], qx = y[4], qy = y[5], qz = y[6];
    const double wx = y[7], wy = y[8], wz = y[9];
    const double s = w[0] * c->inv_m;
    double ddx = s * 2.0 * (qx * qz + qw * qy);
    double ddy = s * 2.0 * (qy * qz - qw * qx);
    double ddz = s * (1.0 - 2.0 * (qx * qx + qy * qy)) - c->g;
    if (c->drag != 0.0) {
        const double r00 = 1.0 - 2.0 * (qy * qy + qz * qz);
        const double r10 = 2.0 * (qx * qy + qw * qz);
        const double r20 = 2.0 * (qx * qz - qw * qy);
        const double r01 = 2.0 * (qx * qy - qw * qz);
        const double r11 = 1.0 - 2.0 * (qx * qx + qz * qz);
        const double r21 = 2.0 * (qy * qz + qw * qx);
        const double ubx = -c->drag * (r00 * vx + r10 * vy + r20 * vz);
        const double uby = -c->drag * (r01 * vx + r11 * vy + r21 * vz);
        ddx += r00 * ubx + r01 * uby;
        ddy += r10 * ubx + r11 * uby;
        ddz += r20 * ubx + r21 * uby;
    }
    d[0] = ddx;
    d[1] = ddy;
    d[2] = ddz;
    d[3] = -0.5 * (qx * wx + qy * wy + qz * wz);
    d[4] = 0.5 * (qw * wx + qy * wz - qz * wy);
    d[5] = 0.5 * (qw * wy + qz * wx - qx * wz);
    d[6] = 0.5 * (qw * wz + qx * wy - qy * wx);
    d[7] = w[1] * c->ijx - c->ax * wy * wz;
    d[8] = w[2] * c->ijy - c->ay * wz * wx;
    d[9] = w[3] * c->ijz - c->az * wx * wy;
}

/* Collective thrust and body torques of the X layout (crazyflie.py). */
static void wrench(const sysim_plant_t *c, const double f[4], double w[4])
{
    w[0] = f[0] + f[1] + f[2] + f[3];
    w[1] = c->a * (-f[0] - f[1] + f[2] + f[3]);
    w[2] = c->a * (-f[0] + f[1] + f[2] - f[3]);
    w[3] = c->k * (-f[0] + f[1] - f[2] + f[3]);
}

/* Motor thrusts after a fraction of the step with decay factor e (exp(-t / tau_m)):
 * the exact solution of the lag on thrust, or on rotor speed (sqrt of thrust, as
 * thrust = k w^2 makes w proportional to sqrt(F)). */
static void motors_at(const sysim_plant_t *c, const double f[4], const double cmd[4], double e,
                      double out[4])
{
    for (int i = 0; i < 4; ++i) {
        if (c->motor_model == SYSIM_MOTOR_ROTOR_SPEED) {
            const double sc = sqrt(cmd[i]);
            const double sw = sc + (sqrt(f[i]) - sc) * e;
            out[i] = sw * sw;
        } else {
            out[i] = cmd[i] + (f[i] - cmd[i]) * e;
        }
    }
}

/* Stage state y + step * k (10 values: v, q, omega). */
static void stage(const double y[10], const double k[10], double step, double out[10])
{
    for (int i = 0; i < 10; ++i)
        out[i] = y[i] + step * k[i];
}

static void rk4_step(const sysim_plant_t *c, double s[SYSIM_STATE_SIZE], const double cmd[4])
{
    const double h = c->h, hh = c->hh, h6 = c->h6;
    double f[4], fh[4], ff[4], w0[4], wh[4], wf[4];
    double y1[10], y2[10], y3[10], y4[10], k1[10], k2[10], k3[10], k4[10];
    for (int i = 0; i < 4; ++i)
        f[i] = s[13 + i];
    motors_at(c, f, cmd, c->e_half, fh);
    motors_at(c, f, cmd, c->e_full, ff);
    wrench(c, f, w0);
    wrench(c, fh, wh);
    wrench(c, ff, wf);
    for (int i = 0; i < 10; ++i)
        y1[i] = s[3 + i];
    deriv(c, y1, w0, k1);
    stage(y1, k1, hh, y2);
    deriv(c, y2, wh, k2);
    stage(y1, k2, hh, y3);
    deriv(c, y3, wh, k3);
    stage(y1, k3, h, y4);
    deriv(c, y4, wf, k4);
    /* position: dp/dt is the stage velocity */
    for (int i = 0; i < 3; ++i)
        s[i] = s[i] + h6 * (y1[i] + 2.0 * (y2[i] + y3[i]) + y4[i]);
    for (int i = 0; i < 10; ++i)
        s[3 + i] = y1[i] + h6 * (k1[i] + 2.0 * (k2[i] + k3[i]) + k4[i]);
    const double qw = s[6], qx = s[7], qy = s[8], qz = s[9];
    /* pow(., 0.5), as Python's ** 0.5 in the reference */
    const double inv_n = 1.0 / pow(qw * qw + qx * qx + qy * qy + qz * qz, 0.5);
    s[6] = qw * inv_n;
    s[7] = qx * inv_n;
    s[8] = qy * inv_n;
    s[9] = qz * inv_n;
    for (int i = 0; i < 4; ++i)
        s[13 + i] = ff[i];
}

int sysim_plant_advance(const sysim_plant_t *plant, double state[SYSIM_STATE_SIZE],
                        const double motor_cmd_n[4])
{
    if (plant == NULL || state == NULL || motor_cmd_n == NULL || plant->n_steps < 1) {
        return SYSIM_BAD_INPUT;
    }
    if (!isfinite(motor_cmd_n[0] + motor_cmd_n[1] + motor_cmd_n[2] + motor_cmd_n[3])) {
        return SYSIM_BAD_INPUT;
    }
    double cmd[4];
    for (int i = 0; i < 4; ++i) {
        const double x = motor_cmd_n[i];
        cmd[i] = x < 0.0 ? 0.0 : (x > plant->tmax ? plant->tmax : x);
    }
    for (int n = 0; n < plant->n_steps; ++n)
        rk4_step(plant, state, cmd);
    return SYSIM_RUNNING;
}

static double now_s(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

static int loop_ok(const sysim_loop_t *L, int k)
{
    return L != NULL && L->params != NULL && L->state != NULL && L->work != NULL &&
           L->input != NULL && L->out != NULL && L->tracks != NULL && L->t_s != NULL &&
           L->r_d_m != NULL && L->v_d_m_s != NULL && L->a_d_m_s2 != NULL && L->pos_m != NULL &&
           L->vel_m_s != NULL && L->quat != NULL && L->mu_m_s2 != NULL && L->psi_d_rad != NULL &&
           L->qp_status != NULL && L->status != NULL && L->tracked != NULL && L->flags != NULL &&
           k >= 0 && k < L->n_ticks;
}

int sysim_observe(sysim_loop_t *L, int k)
{
    if (!loop_ok(L, k))
        return SYSIM_BAD_INPUT;
    const double *s = L->s;
    for (int i = 0; i < 3; ++i) {
        L->pos_m[3 * k + i] = s[i];
        L->vel_m_s[3 * k + i] = s[3 + i];
    }
    for (int i = 0; i < 4; ++i)
        L->quat[4 * k + i] = s[6 + i];
    if (s[2] <= L->ground_z_m)
        return SYSIM_GROUND;
    if (s[7] * s[7] + s[8] * s[8] > 0.5)
        return SYSIM_FLIPPED;
    return SYSIM_RUNNING;
}

int sysim_act(sysim_loop_t *L, int k)
{
    if (!loop_ok(L, k))
        return SYSIM_BAD_INPUT;
    sy_controller_input_t *in = L->input;
    sy_controller_output_t *out = L->out;
    const double t = L->t_s[k];
    const double c0 = now_s();
    sy_status_t st = sy_tracks_predict(L->tracks, (float)t, &in->obstacles);
    if (st < 0) {
        L->error_status = st;
        L->error_in_predict = 1;
        return SYSIM_CONTROL_ERROR;
    }
    in->t_s = (float)t;
    for (int i = 0; i < 3; ++i) {
        in->r_m[i] = (float)L->s[i];
        in->v_m_s[i] = (float)L->s[3 + i];
        in->w_rad_s[i] = (float)L->s[10 + i];
        in->r_d_m[i] = (float)L->r_d_m[3 * k + i];
        in->v_d_m_s[i] = (float)L->v_d_m_s[3 * k + i];
        in->a_d_m_s2[i] = (float)L->a_d_m_s2[3 * k + i];
    }
    for (int i = 0; i < 4; ++i)
        in->q[i] = (float)L->s[6 + i];
    st = sy_controller_step(L->params, L->state, L->work, in, out);
    const double c1 = now_s();
    L->cost_control_s += c1 - c0;
    if (st < 0) {
        L->error_status = st;
        L->error_in_predict = 0;
        return SYSIM_CONTROL_ERROR;
    }
    for (int i = 0; i < 3; ++i)
        L->mu_m_s2[3 * k + i] = (double)out->mu_m_s2[i];
    L->psi_d_rad[k] = (double)out->psi_d_rad;
    L->qp_status[k] = out->diag.qp_status;
    L->status[k] = st;
    L->tracked[k] = in->obstacles.count;
    L->flags[k] = out->diag.flags;
    L->n_done = k + 1;
    int event = SYSIM_RUNNING;
    if (k + 1 < L->n_ticks) {
        double cmd[4];
        for (int i = 0; i < 4; ++i)
            cmd[i] = (double)out->motor_force_n[i];
        event = sysim_plant_advance(&L->plant, L->s, cmd);
    }
    L->cost_plant_s += now_s() - c1;
    return event;
}

int sysim_run(sysim_loop_t *L, int k0, int k1)
{
    for (int k = k0; k < k1; ++k) {
        int event = sysim_observe(L, k);
        if (event != SYSIM_RUNNING)
            return event;
        event = sysim_act(L, k);
        if (event != SYSIM_RUNNING)
            return event;
    }
    return SYSIM_RUNNING;
}
