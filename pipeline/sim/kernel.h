/* Declarations shared by the C kernel and its cffi binding (pipeline/sim/_kernel_build.py). */
typedef struct { double x, y; } pl_vect;

/* Chipmunk entry points, passed in as pointers taken from pymunk's own cffi library, so the
   kernel links against nothing. */
typedef struct {
    void (*space_step)(void *space, double dt);
    void (*space_set_iterations)(void *space, int iterations);
    double (*body_get_angle)(void *body);
    void (*body_set_angle)(void *body, double angle);
    double (*body_get_angular_velocity)(void *body);
    void (*body_set_angular_velocity)(void *body, double w);
    void (*body_set_torque)(void *body, double torque);
    pl_vect (*body_get_velocity)(void *body);
} pl_api;

/* One flipper bat: its stops, its coil and the state the solenoid model keeps. */
typedef struct {
    void *body;
    int moving, pressed, dir, eos_latched, hit_stop, flags;
    double rest, up, eos, tip_arm;
    double torque, ramp_s, ramp_start_fraction, hold_torque, return_torque;
    double eos_torque_fraction, stop_restitution, rest_restitution;
    double strength, press_time, stroke_time;
} pl_bat;

/* Flags a step raises for Python to act on. */
#define PL_EOS 1
#define PL_UP 2
#define PL_SETTLE_UP 4
#define PL_SETTLE_REST 8

int pl_run(const pl_api *api, void *space, void *ball, pl_bat *bats, int nbats, long k0, int n,
           double dt, double max_travel, int iterations_idle, int iterations_moving,
           int *stop);
