/* The physics step loop with the flipper solenoid model, in C.

   pipeline/sim/kernel.py holds the same algorithm in Python, operation for operation, for
   machines where this file was not compiled; tests check that both give identical games.
   Keep the two in step: same formulas, same order of floating-point operations. */
#include <math.h>
#include "kernel.h"

#define SETTLE_ANGLE 0.005235987755982988  /* 0.3 degrees */
#define SETTLE_SPEED 2.0                   /* rad/s */
#define SETTLE_IMPACT 8.0                  /* rad/s: a slower hit on a stop does not rebound */

static double bat_torque(const pl_bat *b, double t) {
    double tau = -b->return_torque;
    if (b->pressed) {
        double drive;
        if (b->hit_stop) {
            drive = b->hold_torque;
        } else if (b->eos_latched) {
            drive = b->eos_torque_fraction * b->torque;
        } else {
            double ramp = (t - b->press_time) / b->ramp_s;
            if (ramp > 1.0) ramp = 1.0;
            drive = b->torque * (b->ramp_start_fraction + (1.0 - b->ramp_start_fraction) * ramp);
        }
        tau += b->strength * drive;
    }
    return b->dir * tau;
}

static int bat_after_substep(const pl_api *api, pl_bat *b, double t) {
    int fl = 0;
    double a = api->body_get_angle(b->body);
    double w = api->body_get_angular_velocity(b->body);
    int d = b->dir;
    if (b->pressed && !b->eos_latched && d * (a - b->eos) >= 0) {
        b->eos_latched = 1;
        fl |= PL_EOS;
    }
    if (d * (a - b->up) >= 0) {
        a = b->up;
        api->body_set_angle(b->body, a);
        if (d * w > 0) {
            w = (d * w < SETTLE_IMPACT) ? 0.0 : -b->stop_restitution * w;
            api->body_set_angular_velocity(b->body, w);
        }
        if (b->pressed && !b->hit_stop) {
            b->hit_stop = 1;
            b->stroke_time = t - b->press_time;
            fl |= PL_UP;
        }
    } else if (d * (a - b->rest) <= 0) {
        a = b->rest;
        api->body_set_angle(b->body, a);
        if (d * w < 0) {
            w = (-d * w < SETTLE_IMPACT) ? 0.0 : -b->rest_restitution * w;
            api->body_set_angular_velocity(b->body, w);
        }
    }
    if (fabs(w) < SETTLE_SPEED) {
        if (b->pressed && b->hit_stop && fabs(a - b->up) < SETTLE_ANGLE)
            fl |= PL_SETTLE_UP;
        else if (!b->pressed && fabs(a - b->rest) < SETTLE_ANGLE)
            fl |= PL_SETTLE_REST;
    }
    b->flags |= fl;
    return fl;
}

int pl_run(const pl_api *api, void *space, void *ball, pl_bat *bats, int nbats, long k0, int n,
           double dt, double max_travel, int iterations_idle, int iterations_moving,
           int *stop) {
    for (int i = 0; i < n; i++) {
        int moving = 0;
        double extra = 0.0;
        for (int j = 0; j < nbats; j++) {
            if (!bats[j].moving) continue;
            moving = 1;
            double tip = fabs(api->body_get_angular_velocity(bats[j].body)) * bats[j].tip_arm;
            if (tip > extra) extra = tip;
        }
        double speed = extra;
        if (ball) {
            pl_vect v = api->body_get_velocity(ball);
            speed = sqrt(v.x * v.x + v.y * v.y) + extra;
        }
        int sub = (int)ceil(speed * dt / max_travel);
        if (sub < 1) sub = 1;
        api->space_set_iterations(space, moving ? iterations_moving : iterations_idle);
        double t = (double)(k0 + i + 1) * dt;
        double h = dt / sub;
        int flags = 0;
        for (int s = 0; s < sub; s++) {
            for (int j = 0; j < nbats; j++)
                if (bats[j].moving) api->body_set_torque(bats[j].body, bat_torque(&bats[j], t));
            api->space_step(space, h);
            for (int j = 0; j < nbats; j++)
                if (bats[j].moving) flags |= bat_after_substep(api, &bats[j], t);
        }
        if (flags || *stop) return i + 1;
    }
    return n;
}
