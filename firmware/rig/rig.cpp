// The firmware in the loop with MuJoCo (rig.h). The physics is MuJoCo's; the actuator model is
// emulator/plant.hpp's, the control is firmware/core's: nothing here models the glove again.
#include "rig.h"

#include <mujoco/mujoco.h>

#include <cmath>
#include <cstring>
#include <deque>
#include <memory>
#include <string>
#include <vector>

#include "../core/firmware.hpp"
#include "../emulator/plant.hpp"
#include "../emulator/sim_set.hpp"

namespace {

using exo::kNAxes;
using exo::kNFsr;
namespace proto = exo::proto;

constexpr size_t kTxCap = 1 << 16;      // link mode: bytes kept while nobody reads
constexpr uint64_t kClockStartUs = 1000000;  // the firmware's clock at boot
constexpr double kHoldOmega = 100.0;   // rad/s: the gear's hold when unpowered, as a stiff spring
constexpr size_t kEventsKept = 256;    // firmware events kept while nobody reads them

struct RigEvent {
  std::string name;
  int32_t axis;
  uint64_t t_us, detail_us;
};

class RigHal : public exo::Hal {
 public:
  explicit RigHal(exo::emu::Plant& plant) : plant_(plant) {}
  uint64_t now_us() override { return now_us_; }
  int32_t encoder_counts(int axis) override { return plant_.encoder(axis); }
  // Every boot finds the model at rest, open (exo_rig_boot), as a homing would leave it.
  bool encoders_absolute() override { return true; }
  uint16_t current_adc(int axis) override { return plant_.current_adc(axis); }
  // On the hand the FSR reads MuJoCo's fingertip contact force; on the bench, its weights.
  uint16_t fsr_adc(int sensor) override {
    return bench ? plant_.fsr_adc(sensor) : plant_.fsr_adc_at(sensor, fingertip_n[sensor]);
  }
  void drive(int axis, float duty, bool enable) override { plant_.drive(axis, duty, enable); }
  void write(const uint8_t* data, size_t n) override {
    if (tx.size() + n > kTxCap) { ++tx_dropped; return; }
    tx.insert(tx.end(), data, data + n);
  }
  // The bench's load cell (the spring plant's, Eq. 18/19); on the hand there is none.
  bool load_cell_n(int axis, float& force_n) override {
    if (!bench) return false;
    force_n = float(plant_.load_cell_n(axis));
    return true;
  }
  // Mounting the load cell or placing a weight puts the glove on the bench; DIGIT_FREE sets
  // the bench finger's way (on the hand the object's own shape decides which digit meets
  // it); JAM and SENSOR_PIN as the emulator takes them; link and firmware faults (unplug,
  // reset, telemetry stall) need the link's owner and are refused here.
  exo::SimResult sim_set(uint8_t kind, uint8_t target, float value) override {
    exo::SimResult r = exo::emu::check_sim_set(kind, target, value);
    if (r != exo::SimResult::OK) return r;
    const int fsr = int(target) - proto::kCalTargetFsrFirst;
    switch (proto::SimKind(kind)) {
      case proto::SimKind::FSR_WEIGHT_G: plant_.set_weight_g(fsr, value); bench = true; return r;
      case proto::SimKind::LOAD_CELL_ANGLE_RAD:
        plant_.set_load_cell_angle(target, value);
        bench = true;
        return r;
      case proto::SimKind::DIGIT_FREE: plant_.set_object_in_way(target, value == 0); return r;
      case proto::SimKind::JAM: plant_.axis(target).jammed = value == 1; return r;
      case proto::SimKind::SENSOR_PIN:
        if (exo::emu::is_axis_target(target)) plant_.axis(target).sense_stuck_high = value == 1;
        else plant_.set_fsr_stuck_high(fsr, value == 1);
        return r;
      default: return exo::SimResult::BAD_VALUE;
    }
  }
  void event(const char* name, int axis, uint64_t t_us, uint64_t detail_us) override {
    if (events.size() >= kEventsKept) events.pop_front();
    events.push_back(RigEvent{name, axis, t_us, detail_us});
  }
  uint64_t now_us_ = kClockStartUs;
  double fingertip_n[kNFsr] = {};
  bool bench = false;
  std::vector<uint8_t> tx;
  std::deque<RigEvent> events;
  uint32_t tx_dropped = 0;

 private:
  exo::emu::Plant& plant_;
};

}  // namespace

struct ExoRig {
  explicit ExoRig(uint32_t seed) : plant(make_cfg(seed)), hal(plant) {}
  static exo::emu::PlantConfig make_cfg(uint32_t seed) {
    exo::emu::PlantConfig c;
    c.seed = seed;
    return c;
  }

  exo::emu::Plant plant;
  RigHal hal;
  std::unique_ptr<exo::Firmware> fw;
  uint32_t boots = 0;
  std::string device_id = "EXOGLOVE-SIM-001";
  uint32_t boot_id = 0;       // 0: number the boots 1, 2, ...
  const mjModel* m = nullptr;
  mjData* d = nullptr;
  int32_t qpos[kNAxes] = {};
  int32_t dof[kNAxes] = {};
  int32_t fsr_adr[kNFsr] = {};
  bool self_locking = false;  // the drive's model (actuate)
  bool holding[kNAxes] = {};
  bool carried[kNAxes] = {};      // self-locking: held to an anchor moving at the free speed
  double hold_at[kNAxes] = {};
  double hold_speed[kNAxes] = {};
  double motor_force[kNAxes] = {};
  bool link_mode = false;
  bool frozen = false;        // the physics went non-finite: the world stands still
  bool poison = false;
  uint32_t plant_faults = 0;
  uint16_t host_seq = 0;
  uint64_t t0_us = kClockStartUs;
  double t0_s = 0;
  double save_time = 0;
  int bad_warnings = 0;
  std::vector<double> save_qpos, save_qvel, save_act;
  proto::Receiver host_rx{false};

  int warnings() const {
    return d->warning[mjWARN_BADQACC].number + d->warning[mjWARN_BADQVEL].number +
           d->warning[mjWARN_BADQPOS].number;
  }

  template <class Msg>
  int send(const Msg& msg, proto::MsgType type) {
    uint8_t buf[proto::kMaxWireBytes];
    uint16_t seq = ++host_seq;
    size_t n = proto::build_frame(msg, seq, buf, sizeof(buf));
    hal.tx.clear();
    fw->on_rx(buf, n);
    int status = -1;
    host_rx.feed(hal.tx.data(), hal.tx.size(), [&](uint16_t, const auto& reply) {
      if constexpr (std::is_same_v<std::decay_t<decltype(reply)>, proto::Ack>) {
        if (reply.acked_type == uint8_t(type) && reply.acked_seq == seq) status = reply.status;
      }
    });
    hal.tx.clear();
    return status;
  }

  void sense_physics() {
    for (int i = 0; i < kNAxes; ++i) {
      exo::emu::AxisPlant& a = plant.axis(i);
      a.x = d->qpos[qpos[i]];
      a.v = d->qvel[dof[i]];
    }
    for (int j = 0; j < kNFsr; ++j) hal.fingertip_n[j] = d->sensordata[fsr_adr[j]];
  }

  // The force of each actuator on its nut for the next physics step. Unpowered (or seized)
  // the gear holds the nut where it stands, as a stiff spring. Powered, the motor's force
  // drives the nut, and the load on it may drive the motor back (the model the simulation's
  // figures are made with), or not (`self_locking`, drive_self_locking).
  void actuate() {
    for (int i = 0; i < kNAxes; ++i) {
      exo::emu::AxisPlant& a = plant.axis(i);
      double f = a.motor_force(plant.duty(i), plant.enabled(i), a.v);
      if (self_locking) {
        f = drive_self_locking(i, f);
      } else if (plant.enabled(i) && !a.jammed) {
        holding[i] = false;
      } else {
        if (!holding[i]) { holding[i] = true; hold_at[i] = a.x; }
        f = hold_force(i);
      }
      a.load = f;
      motor_force[i] = f;
      d->qfrc_applied[dof[i]] = f;
    }
  }

  // The real 1000:1 gear and lead screw do not back-drive: the nut moves only the way its
  // motor drives it, no faster than the motor turns free at that duty, and a load the motor
  // cannot move stalls the motor where it stands (its current is a locked rotor's, whatever
  // the load the screw then carries). `f`: the motor's force at the nut's speed.
  double drive_self_locking(int i, double f) {
    exo::emu::AxisPlant& a = plant.axis(i);
    const double duty = plant.duty(i);
    const bool drives = plant.enabled(i) && !a.jammed && duty != 0.0;
    const double dir = duty > 0 ? 1.0 : -1.0;
    if (!drives) {
      if (!holding[i] || carried[i]) hold(i, 0.0);
    } else if (carried[i]) {
      // Carried at the motor's free speed while the load still pulls the nut along.
      hold_speed[i] = a.free_speed(duty);
      if (dir * a.v < 0 || dir * hold_force(i) >= 0) holding[i] = carried[i] = false;
    } else if (holding[i]) {
      // Held while the load asks more of the hold than the stalled motor pushes with.
      if (dir * a.stall_force(duty) >= dir * hold_force(i)) holding[i] = false;
    }
    if (drives && !holding[i]) {
      if (dir * a.v < 0) {
        hold(i, 0.0);  // pushed back against the drive: the screw locks here
      } else if (dir * a.v > dir * a.free_speed(duty)) {
        hold(i, a.free_speed(duty));  // pulled along: the screw keeps it to the motor's speed
      }
    }
    if (!holding[i]) return f;
    if (drives) {
      if (carried[i]) a.amps = 0.0;  // the motor turns free: its back-EMF meets the drive
      else a.stall(duty);
    }
    return hold_force(i);
  }

  // Holds the nut, from where it stands, to an anchor moving at `speed` (0: held still; the
  // motor's free speed: carried at it), carrying from the first step the force the drive last
  // put on it (the hold takes the load over without a jump; without it a hold that starts
  // slack lets go at once, and a loaded nut stutters back).
  void hold(int i, double speed) {
    const exo::emu::AxisPlant& a = plant.axis(i);
    holding[i] = true;
    carried[i] = speed != 0.0;
    hold_speed[i] = speed;
    hold_at[i] = a.x + motor_force[i] / (a.mass * kHoldOmega * kHoldOmega);
  }

  // The stiff spring-damper of a held nut (0 when not held).
  double hold_force(int i) const {
    if (!holding[i]) return 0.0;
    const exo::emu::AxisPlant& a = plant.axis(i);
    return -a.mass * kHoldOmega * (kHoldOmega * (a.x - hold_at[i]) + 2.0 * (a.v - hold_speed[i]));
  }

  // Moves the anchors of the carried nuts on by one physics step.
  void advance_holds(double dt) {
    for (int i = 0; i < kNAxes; ++i)
      if (holding[i]) hold_at[i] += hold_speed[i] * dt;
  }

  void save() {
    std::memcpy(save_qpos.data(), d->qpos, sizeof(double) * m->nq);
    std::memcpy(save_qvel.data(), d->qvel, sizeof(double) * m->nv);
    if (m->na) std::memcpy(save_act.data(), d->act, sizeof(double) * m->na);
    save_time = d->time;
  }

  bool finite() const {
    for (int k = 0; k < m->nq; ++k) if (!std::isfinite(d->qpos[k])) return false;
    for (int k = 0; k < m->nv; ++k) if (!std::isfinite(d->qvel[k])) return false;
    return true;
  }

  void blow_up() {
    // Back to the last good state, at rest; every current sense pinned at full scale.
    // MuJoCo may have reset the data on its own (autoreset): the clock and state go back.
    d->time = save_time;
    std::memcpy(d->qpos, save_qpos.data(), sizeof(double) * m->nq);
    std::memset(d->qvel, 0, sizeof(double) * m->nv);
    if (m->na) std::memcpy(d->act, save_act.data(), sizeof(double) * m->na);
    for (int i = 0; i < kNAxes; ++i) {
      d->qfrc_applied[dof[i]] = 0;
      plant.axis(i).sense_stuck_high = true;
    }
    mj_forward(m, d);
    frozen = true;
    ++plant_faults;
  }

  int step(int n) {
    const uint64_t dt_us = uint64_t(std::llround(m->opt.timestep * 1e6));
    int status = 0;
    for (int k = 0; k < n; ++k) {
      if (hal.bench) {
        // On the bench the spring-damper finger is the load; the MuJoCo world stands still.
        plant.step(m->opt.timestep);
        for (int i = 0; i < kNAxes; ++i) motor_force[i] = plant.axis(i).load;
        hal.now_us_ += dt_us;
      } else if (!frozen) {
        sense_physics();
        actuate();
        save();
        if (poison) { d->qvel[dof[0]] = NAN; poison = false; }
        mj_step(m, d);
        advance_holds(m->opt.timestep);
        int w = warnings();
        if (w != bad_warnings || !finite()) {
          bad_warnings = w;
          blow_up();
          status = 1;
        }
        sense_physics();
        hal.now_us_ = t0_us + uint64_t(std::llround((d->time - t0_s) * 1e6));
      } else {
        hal.now_us_ += dt_us;
      }
      fw->poll();
      if (!link_mode) hal.tx.clear();
    }
    return status;
  }

  // The clock goes on from where it is while MuJoCo's restarts at the data's time.
  void anchor_clock() {
    t0_us = hal.now_us_;
    t0_s = d ? d->time : 0.0;
  }
};

extern "C" {

int exo_rig_abi(void) { return EXO_RIG_ABI; }

ExoRig* exo_rig_new(uint32_t seed) { return new ExoRig(seed); }

void exo_rig_free(ExoRig* rig) { delete rig; }

int exo_rig_bind(ExoRig* rig, void* model, void* data, const int32_t* qposadr,
                 const int32_t* dofadr, const int32_t* fsr_sensor_adr) {
  const mjModel* m = static_cast<const mjModel*>(model);
  mjData* d = static_cast<mjData*>(data);
  if (!m || !d) return -1;
  for (int i = 0; i < kNAxes; ++i) {
    if (qposadr[i] < 0 || qposadr[i] >= m->nq || dofadr[i] < 0 || dofadr[i] >= m->nv) return -2;
  }
  for (int j = 0; j < kNFsr; ++j)
    if (fsr_sensor_adr[j] < 0 || fsr_sensor_adr[j] >= m->nsensordata) return -3;
  rig->m = m;
  rig->d = d;
  std::memcpy(rig->qpos, qposadr, sizeof(rig->qpos));
  std::memcpy(rig->dof, dofadr, sizeof(rig->dof));
  std::memcpy(rig->fsr_adr, fsr_sensor_adr, sizeof(rig->fsr_adr));
  rig->save_qpos.assign(size_t(m->nq), 0.0);
  rig->save_qvel.assign(size_t(m->nv), 0.0);
  rig->save_act.assign(size_t(m->na), 0.0);
  return 0;
}

void exo_rig_axis_constants(const ExoRig* rig, double* inertia, double* emf_damping) {
  for (int i = 0; i < kNAxes; ++i) {
    exo::emu::Plant& p = const_cast<ExoRig*>(rig)->plant;
    inertia[i] = p.axis(i).mass;
    emf_damping[i] = p.axis(i).emf_damping();
  }
}

void exo_rig_place(ExoRig* rig, uint32_t noise_seed) {
  rig->plant.reseed(noise_seed);
  for (int i = 0; i < kNAxes; ++i) {
    exo::emu::AxisPlant& a = rig->plant.axis(i);
    a.amps = a.load = 0;
    a.x = a.v = 0;
    if (rig->frozen) a.sense_stuck_high = false;  // the blown-up world's pins, not injected ones
    rig->plant.set_load_cell_angle(i, 0.0);
    rig->plant.set_object_in_way(i, true);
    rig->holding[i] = rig->carried[i] = false;
    rig->hold_speed[i] = 0;
    rig->motor_force[i] = 0;
  }
  for (int j = 0; j < kNFsr; ++j) rig->plant.set_weight_g(j, 0.0);
  rig->hal.bench = false;
  rig->frozen = false;
  rig->poison = false;
  rig->anchor_clock();
  if (rig->d) { rig->bad_warnings = rig->warnings(); rig->sense_physics(); }
}

void exo_rig_boot(ExoRig* rig, uint32_t noise_seed) {
  for (int i = 0; i < kNAxes; ++i) {
    exo::emu::AxisPlant& a = rig->plant.axis(i);
    a.jammed = a.sense_stuck_high = false;
    rig->plant.drive(i, 0.0f, false);
  }
  for (int j = 0; j < kNFsr; ++j) rig->plant.set_fsr_stuck_high(j, false);
  rig->hal.now_us_ = kClockStartUs;
  exo_rig_place(rig, noise_seed);
  rig->hal.tx.clear();
  rig->hal.events.clear();
  rig->host_rx = proto::Receiver(false);
  rig->host_seq = 0;
  ++rig->boots;
  uint32_t boot_id = rig->boot_id ? rig->boot_id : rig->boots;
  rig->fw = std::make_unique<exo::Firmware>(rig->hal, rig->device_id.c_str(), boot_id);
  rig->fw->poll();
}

void exo_rig_set_identity(ExoRig* rig, const char* device_id, uint32_t boot_id) {
  rig->device_id = device_id ? device_id : "";
  rig->boot_id = boot_id;
}

void exo_rig_set_self_locking(ExoRig* rig, int on) {
  rig->self_locking = on != 0;
  for (int i = 0; i < kNAxes; ++i) {
    rig->holding[i] = rig->carried[i] = false;
    rig->hold_speed[i] = 0;
  }
}

int exo_rig_sim_set(ExoRig* rig, uint8_t kind, uint8_t target, float value) {
  return int(rig->hal.sim_set(kind, target, value));
}

int exo_rig_next_event(ExoRig* rig, char* name, size_t cap, int32_t* axis, uint64_t* t_us,
                       uint64_t* detail_us) {
  if (rig->hal.events.empty() || cap == 0) return 0;
  const RigEvent& e = rig->hal.events.front();
  size_t n = e.name.size() < cap - 1 ? e.name.size() : cap - 1;
  std::memcpy(name, e.name.data(), n);
  name[n] = 0;
  *axis = e.axis;
  *t_us = e.t_us;
  *detail_us = e.detail_us;
  rig->hal.events.pop_front();
  return 1;
}

int exo_rig_open(ExoRig* rig) {
  proto::Hello h;
  h.protocol_version = proto::kProtocolVersion;
  rig->send(h, proto::MsgType::HELLO);
  return rig->send(proto::Arm{}, proto::MsgType::ARM);
}

int exo_rig_command(ExoRig* rig, const uint8_t* modes, const float* setpoints) {
  proto::Command c;
  for (int i = 0; i < kNAxes; ++i) { c.mode[i] = modes[i]; c.setpoint[i] = setpoints[i]; }
  return rig->send(c, proto::MsgType::COMMAND);
}

int exo_rig_stop(ExoRig* rig) { return rig->send(proto::Stop{}, proto::MsgType::STOP); }

int exo_rig_step(ExoRig* rig, int n) {
  if (!rig->fw || !rig->d) return -1;
  return rig->step(n);
}

void exo_rig_state(const ExoRig* rig, ExoRigState* out) {
  std::memset(out, 0, sizeof(*out));
  if (!rig->fw) return;
  const exo::Firmware& fw = *rig->fw;
  ExoRig* r = const_cast<ExoRig*>(rig);
  out->time_us = r->hal.now_us_;
  for (int i = 0; i < kNAxes; ++i) {
    const exo::AxisState& a = fw.axis(i);
    out->position[i] = a.position;
    out->speed[i] = a.speed;
    out->current_a[i] = a.current_a;
    out->force[i] = a.force;
    out->duty[i] = a.duty;
    out->mode[i] = uint8_t(a.mode);
    out->motor_force[i] = rig->motor_force[i];
    out->winding_a[i] = r->plant.axis(i).amps;
  }
  for (int j = 0; j < kNFsr; ++j) out->fsr_n[j] = fw.fsr_force_n(j);
  out->faults = fw.faults();
  out->armed = fw.armed() ? 1 : 0;
  out->control_ticks = fw.control_ticks();
  out->overruns = fw.control_overruns();
  out->plant_faults = rig->plant_faults;
  out->bench = rig->hal.bench ? 1 : 0;
  out->frozen = rig->frozen ? 1 : 0;
}

void exo_rig_rx(ExoRig* rig, const uint8_t* data, size_t n) {
  rig->link_mode = true;
  if (rig->fw) rig->fw->on_rx(data, n);
}

size_t exo_rig_tx(ExoRig* rig, uint8_t* out, size_t cap) {
  rig->link_mode = true;
  std::vector<uint8_t>& tx = rig->hal.tx;
  size_t n = tx.size() < cap ? tx.size() : cap;
  std::memcpy(out, tx.data(), n);
  tx.erase(tx.begin(), tx.begin() + long(n));
  return n;
}

void exo_rig_poison(ExoRig* rig) { rig->poison = true; }

}  // extern "C"
