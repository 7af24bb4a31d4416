/* The firmware in the loop with MuJoCo: the firmware core (firmware/core, the sources the
 * Teensy compiles) drives the actuator model (emulator/plant.hpp: motor, lead screw, current
 * and FSR sensing), and the MuJoCo hand and object are the load on each nut. A C ABI, loaded
 * from Python with ctypes (sim/firmware_rig.py).
 *
 * One physics step (exo_rig_step): each nut's position and speed come from MuJoCo, the motor
 * model turns the firmware's duty into a force on the nut (qfrc_applied), mj_step advances the
 * hand and object, then the firmware polls (its 100 Hz control loop and 10 Hz telemetry run on
 * simulated time). Unpowered, the non-back-drivable gear holds the nut where it stopped.
 *
 * Two ways to talk to the firmware: in process (exo_rig_open/command/stop build the same wire
 * frames a host sends and read back the ACKs), or as bytes on a link (exo_rig_rx/exo_rig_tx,
 * the physics emulator behind a pseudo-terminal, sim/emulator.py).
 *
 * Two loads on the nuts: the MuJoCo hand and object, or the calibration bench (the actuator
 * model's own spring-damper finger with its load cell and FSR weights, plant.hpp step). A
 * SIM_SET LOAD_CELL_ANGLE_RAD or FSR_WEIGHT_G puts the glove on the bench (the MuJoCo world
 * then stands still); exo_rig_place puts it back on the hand for a new task.
 */
#ifndef EXO_RIG_H
#define EXO_RIG_H
#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

#define EXO_RIG_ABI 3
#define EXO_RIG_AXES 6
#define EXO_RIG_FSRS 2

typedef struct ExoRig ExoRig;

/* What the firmware measures and decides (the numbers its TELEMETRY carries), and what the
 * model knows that the firmware does not (motor_force_n, winding_a: the truth, for tests). */
typedef struct {
  uint64_t time_us;
  double position[EXO_RIG_AXES];     /* m, rad (encoder) */
  double speed[EXO_RIG_AXES];        /* m/s, rad/s */
  double current_a[EXO_RIG_AXES];    /* filtered current sense, signed by drive direction */
  double force[EXO_RIG_AXES];        /* N, N*m: the firmware's estimate from current */
  double duty[EXO_RIG_AXES];
  double motor_force[EXO_RIG_AXES];  /* truth: force (torque) the motor puts on the nut */
  double winding_a[EXO_RIG_AXES];    /* truth: winding current */
  double fsr_n[EXO_RIG_FSRS];        /* the firmware's FSR estimate */
  uint8_t mode[EXO_RIG_AXES];
  uint32_t faults;                   /* protocol fault bits, as TELEMETRY.faults */
  uint8_t armed;
  uint32_t control_ticks;
  uint32_t overruns;
  uint32_t plant_faults;             /* physics steps that went non-finite (see exo_rig_step) */
  uint8_t bench;                     /* 1: on the calibration bench, 0: on the MuJoCo hand */
  uint8_t frozen;                    /* 1: the physics went non-finite, the world stands still */
} ExoRigState;

int exo_rig_abi(void);
/* seed draws the actuator model's hidden constants as the emulator's --seed does. */
ExoRig* exo_rig_new(uint32_t seed);
void exo_rig_free(ExoRig* rig);
/* The MuJoCo model and data (mjModel*, mjData* as addresses), and per axis the qpos and dof
 * address of its joint; fsr_sensor_adr: sensordata index of each fingertip touch sensor.
 * Binding again moves the rig (and its running firmware) to another scene: exo_rig_place
 * next. */
int exo_rig_bind(ExoRig* rig, void* model, void* data, const int32_t* qposadr,
                 const int32_t* dofadr, const int32_t* fsr_sensor_adr);
/* The reflected inertia (kg, kg*m^2) and back-EMF damping of each axis' actuator model. */
void exo_rig_axis_constants(const ExoRig* rig, double* inertia, double* emf_damping);
/* Power-up: a new firmware core (new boot), the model at rest, sensor noise from noise_seed.
 * Call after the MuJoCo data is reset: the firmware's clock starts at data->time. */
void exo_rig_boot(ExoRig* rig, uint32_t noise_seed);
/* The device id and boot id the next exo_rig_boot reports in HELLO_REPLY (default
 * "EXOGLOVE-SIM-001" and a boot counter 1, 2, ...; boot_id 0 keeps the counter). */
void exo_rig_set_identity(ExoRig* rig, const char* device_id, uint32_t boot_id);
/* A new task without a power-up: after the MuJoCo data was reset and the object placed (or
 * the rig bound to another scene), the firmware keeps running (its session, arming and clock
 * go on); the model restarts at rest on the hand (off the bench, a blown-up world thawed),
 * sensor noise from noise_seed. */
void exo_rig_place(ExoRig* rig, uint32_t noise_seed);
/* A SimKind setting applied as the firmware's HAL takes SIM_SET (out of band: a bench
 * fixture's wiring). Returns the SimResult (0 OK). */
int exo_rig_sim_set(ExoRig* rig, uint8_t kind, uint8_t target, float value);

/* The drive's model on the MuJoCo hand: 0 (the default), the motor may be driven back by its
 * load while powered; 1, self-locking, as the real gear and lead screw are (rig.cpp,
 * drive_self_locking). Holds nothing over from the other model. The calibration bench's
 * spring plant (plant.hpp step) keeps its own drive, which back-drives while powered. */
void exo_rig_set_self_locking(ExoRig* rig, int on);
/* The oldest firmware event not yet read (armed, watchdog, released, stall, ...): copies its
 * name (NUL-terminated, at most cap bytes) and returns 1, or returns 0 when there is none.
 * At most 256 are kept; older ones are dropped. */
int exo_rig_next_event(ExoRig* rig, char* name, size_t cap, int32_t* axis, uint64_t* t_us,
                       uint64_t* detail_us);
/* In process: HELLO and ARM as a host sends them. Returns the ARM's ACK status. */
int exo_rig_open(ExoRig* rig);
/* One COMMAND frame (modes and setpoints per axis, SI). Returns the ACK status the firmware
 * answered (CLAMPED, NOT_ARMED, ...), or -1 when it answered none (accepted as sent). */
int exo_rig_command(ExoRig* rig, const uint8_t* modes, const float* setpoints);
int exo_rig_stop(ExoRig* rig);
/* n physics steps. Returns 0, or 1 when the physics went non-finite: MuJoCo's state is reset
 * to the step before, the nuts freeze and every current sense reads full scale, so the
 * firmware faults (SENSOR_RANGE) and releases as it would on a broken sensor. */
int exo_rig_step(ExoRig* rig, int n);
void exo_rig_state(const ExoRig* rig, ExoRigState* out);
/* Link mode: bytes from the host, and the firmware's bytes out (returns how many copied). */
void exo_rig_rx(ExoRig* rig, const uint8_t* data, size_t n);
size_t exo_rig_tx(ExoRig* rig, uint8_t* out, size_t cap);
/* Test hook: makes the physics blow up at the next step (NaN in a nut's velocity). */
void exo_rig_poison(ExoRig* rig);

#ifdef __cplusplus
}
#endif
#endif
