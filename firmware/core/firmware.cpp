#include "firmware.hpp"

#include <cmath>
#include <cstring>

namespace exo {

namespace {

using proto::AckStatus;
using proto::MsgType;

constexpr uint32_t kLatchable = proto::fault::HEARTBEAT_TIMEOUT | proto::fault::OVER_FORCE |
                                proto::fault::OVER_POSITION | proto::fault::STALL |
                                proto::fault::SENSOR_RANGE;
// PID correction around the feed-forward duty: +-(base + share x feed-forward). Bounds the
// overshoot on contact (the 2 Hz filter delays the loop by ~0.25 s) while leaving room for
// a motor 30 % off its nominal constants.
constexpr float kCurrentAuthorityBase = 0.05f;
constexpr float kCurrentAuthorityShare = 0.3f;
constexpr float kForceModeMinDuty = -0.3f;
constexpr float kSpeedSmoothing = 0.3f;
// POSITION's current limit (params::kPositionForceShare) and FORCE's current margin
// (params::kForceCurrentMargin) come from glove_params.toml [actuators], with their reasons.

// Gains: current loop error in A -> duty; position loop error in m (rad) -> duty.
constexpr PidGains kCurrentGains{0.5f, 3.0f, 0.0f};
constexpr PidGains kLinearPositionGains{400.0f, 200.0f, 1.0f};
constexpr PidGains kRotaryPositionGains{3.0f, 1.5f, 0.05f};

// NaN gives lo: no bound is lifted by a value that compares false with everything.
float clampf(float v, float lo, float hi) { return v > hi ? hi : (v >= lo ? v : lo); }

// The drive of a digit POSITION holds blocked (an object, a stiff hand at the hand probe's
// force cap): the nominal stall duty of its current limit plus the back-EMF of the stall
// speed. Below the supervisor's stall duty, such a hold never faults STALL however long.
constexpr float position_hold_duty(float limit, float nominal_per_a, float stall_speed,
                                   float speed_max) {
  return params::kPositionForceShare * limit / nominal_per_a * kMotorResistanceOhm /
             params::kSupplyV + stall_speed / speed_max;
}
static_assert(position_hold_duty(params::kLinearForceMaxN, kNominalNPerA,
                                 SafetyConfig{}.stall_speed_mps, params::kLinearSpeedMaxMps) <
                  SafetyConfig{}.stall_duty,
              "a digit POSITION holds blocked would fault STALL: lower position_force_share");
static_assert(position_hold_duty(params::kRotaryTorqueMaxNm, kNominalNmPerA,
                                 SafetyConfig{}.stall_speed_radps,
                                 params::kRotarySpeedMaxRadps) < SafetyConfig{}.stall_duty,
              "the thumb CMC held blocked in POSITION would fault STALL");
// An ease neither stalls (below the stall duty, shorter than the stall time) nor so eases again.
static_assert(SafetyConfig{}.ease_duty < SafetyConfig{}.stall_duty &&
              SafetyConfig{}.ease_s < SafetyConfig{}.stall_time_s,
              "an ease could fault STALL and ease again");

}  // namespace

Firmware::Firmware(Hal& hal, const char* device_id, uint32_t boot_id)
    : hal_(hal),
      boot_id_(boot_id),
      control_task_(uint64_t(1e6f / params::kControlHz)),
      telemetry_task_(uint64_t(1e6f / params::kTelemetryHz)),
      telemetry_hz_(uint16_t(params::kTelemetryHz)),
      fsr_circuit_{params::kFsrSupplyV, params::kFsrPulldownOhm, params::kAdcRefV, params::kAdcBits} {
  for (size_t k = 0; k < sizeof(device_id_) && device_id[k]; ++k) device_id_[k] = device_id[k];
  for (int i = 0; i < kNAxes; ++i) {
    filters_[i].design(params::kCurrentFilterOrder, params::kCurrentFilterCutoffHz, params::kControlHz);
    current_pid_[i] = Pid(kCurrentGains);
    position_pid_[i] = Pid(is_linear(i) ? kLinearPositionGains : kRotaryPositionGains);
    tables_[i] = PiecewiseLinear::line(is_linear(i) ? kNominalNPerA : kNominalNmPerA);
    axes_[i].homed = hal_.encoders_absolute();
  }
  // FSR-402 force-conductance guide: about 1 N per 80 uS below 1000 uS (until calibrated).
  for (int j = 0; j < kNFsr; ++j) tables_[kNAxes + j] = PiecewiseLinear::line(1.0f / 80.0f);
}

uint32_t Firmware::faults() const {
  uint32_t f = latched_;
  for (const AxisState& a : axes_) f |= a.faults;
  if (!armed_) f |= proto::fault::NOT_ARMED;
  if (!hello_seen_) f |= proto::fault::RESET;
  return f;
}

float Firmware::force_limit(int i) const {
  return is_linear(i) ? params::kLinearForceMaxN : params::kRotaryTorqueMaxNm;
}

// The closing duty whose stall current gives limit x factor through the calibration table:
// the motor cannot push harder than that even if the current reading is wrong.
float Firmware::duty_cap(int i) const {
  float amps = tables_[i].inverse(force_limit(i) * safety.duty_cap_force_factor);
  return clampf(amps * kMotorResistanceOhm / params::kSupplyV, 0.0f, 1.0f);
}

// The closing duty of POSITION: the winding current I = (V duty - k_v v) / R stays below the
// current of params::kPositionForceShare x the limit at the nut's present speed (back-EMF
// k_v v from the no-load speed), so the approach in free space keeps full speed and a blocked
// digit's drive falls to the stall duty of that force. FORCE bounds its current the same way.
float Firmware::position_duty_limit(int i) const {
  return current_duty_limit(i, tables_[i].inverse(force_limit(i) * params::kPositionForceShare));
}

// The closing duty at which the winding current reaches `amps` at the nut's present speed.
float Firmware::current_duty_limit(int i, float amps) const {
  const AxisState& a = axes_[i];
  float noload = is_linear(i) ? params::kLinearSpeedMaxMps : params::kRotarySpeedMaxRadps;
  float emf = a.speed / noload;  // opening (back-driven): less drive, the current stays bounded
  return clampf(amps * kMotorResistanceOhm / params::kSupplyV + emf, -1.0f, 1.0f);
}

struct Firmware::Handler {
  Firmware& fw;
  uint16_t seq;

  void operator()(const proto::Hello& m) {
    // A new host (restart, reconnect) never inherits motion: disarm, release movers. A HELLO
    // of another protocol version ends the session too, opens none, and is refused.
    fw.session_ = m.protocol_version == proto::kProtocolVersion;
    fw.hello_seen_ = fw.hello_seen_ || fw.session_;
    if (fw.armed_) fw.release_all(0);
    fw.armed_ = false;
    if (!fw.session_) fw.ack(MsgType::HELLO, seq, AckStatus::BAD_VERSION);
    proto::HelloReply r;
    r.protocol_version = proto::kProtocolVersion;
    for (int k = 0; k < 3; ++k) r.firmware_version[k] = kFirmwareVersion[k];
    std::memcpy(r.device_id, fw.device_id_, sizeof(r.device_id));
    r.boot_id = fw.boot_id_;
    r.n_actuators = kNAxes;
    r.control_hz = uint16_t(params::kControlHz);
    r.telemetry_hz = fw.telemetry_hz_;
    r.max_frame_bytes = uint16_t(proto::kMaxFrameBytes);
    fw.send(r);
  }
  void operator()(const proto::Arm&) {
    if (!fw.session_) return fw.ack(MsgType::ARM, seq, AckStatus::BAD_STATE);
    // Clear latched faults whose cause is gone.
    fw.latched_ &= ~kLatchable;
    bool blocked = false;
    for (int i = 0; i < kNAxes; ++i) {
      AxisState& a = fw.axes_[i];
      uint32_t keep = 0;
      // The cause is gone when the current now reads below the limit (any filter still
      // remembers the fault's readings).
      if ((a.faults & proto::fault::OVER_FORCE) && a.force_now > fw.force_limit(i)) keep |= proto::fault::OVER_FORCE;
      float margin = is_linear(i) ? fw.safety.position_margin_m : fw.safety.position_margin_rad;
      if ((a.faults & proto::fault::OVER_POSITION) &&
          (a.position > params::kPositionMax[i] + margin || a.position < params::kPositionMin[i] - margin))
        keep |= proto::fault::OVER_POSITION;
      a.faults = keep;
      // A homing's blocked time goes on: ARMs closer than home_stall_s must not keep it
      // from ever finding the end stop.
      if (a.homed || a.mode != Mode::RELEASE) a.stall_s = 0;
      blocked = blocked || keep != 0;
    }
    if (blocked) return fw.ack(MsgType::ARM, seq, AckStatus::BAD_STATE);
    fw.armed_ = true;
    fw.last_valid_us_ = fw.hal_.now_us();
    fw.hal_.event("armed", -1, fw.last_valid_us_, 0);
    fw.ack(MsgType::ARM, seq, AckStatus::OK);
  }
  void operator()(const proto::Command& m) {
    if (!fw.armed_) return fw.ack(MsgType::COMMAND, seq, AckStatus::NOT_ARMED);
    for (int i = 0; i < kNAxes; ++i)
      if (m.mode[i] > uint8_t(Mode::RELEASE)) return fw.ack(MsgType::COMMAND, seq, AckStatus::BAD_VALUE);
    bool clamped = false, unhomed = false;
    for (int i = 0; i < kNAxes; ++i) {
      AxisState& a = fw.axes_[i];
      Mode mode = Mode(m.mode[i]);
      float v = m.setpoint[i];
      float lo = 0, hi = 0;
      if (mode == Mode::FORCE) { lo = 0; hi = fw.force_limit(i); }
      if (mode == Mode::POSITION) { lo = params::kPositionMin[i]; hi = params::kPositionMax[i]; }
      if (mode == Mode::FORCE || mode == Mode::POSITION) {
        float c = clampf(v, lo, hi);
        clamped = clamped || c != v;
        v = c;
      } else {
        v = 0;
      }
      // A faulted axis only opens, OFF asked for included: OFF alone would leave it closed.
      // So does one not yet homed (its position is unknown): FORCE or POSITION is refused.
      // An ease is not cut short by OFF either: OFF would keep the push it backs off.
      if (!a.homed) unhomed = unhomed || mode == Mode::FORCE || mode == Mode::POSITION;
      if (a.faults != 0 || !a.homed) mode = Mode::RELEASE;
      if (mode == Mode::OFF && a.mode == Mode::RELEASE && a.easing) continue;
      if (mode == Mode::RELEASE) {
        // Open at the safe speed from wherever the axis is, then OFF.
        if (fw.needs_release(i)) fw.start_release(i);
        continue;
      }
      if (mode != a.mode) { fw.current_pid_[i].reset(); fw.position_pid_[i].reset(); }
      a.mode = mode;
      a.easing = false;
      a.ease_then = EaseThen::OFF;
      if (mode != Mode::OFF) a.rests_open = false;  // it moves off where it rested open
      a.setpoint = v;
    }
    fw.last_valid_us_ = fw.hal_.now_us();
    fw.last_cmd_seq_ = seq;
    if (unhomed) fw.ack(MsgType::COMMAND, seq, AckStatus::BAD_STATE);
    else if (clamped) fw.ack(MsgType::COMMAND, seq, AckStatus::CLAMPED);
  }
  void operator()(const proto::Heartbeat&) {
    if (fw.armed_) fw.last_valid_us_ = fw.hal_.now_us();
  }
  void operator()(const proto::Stop&) {
    fw.release_all(0);
    fw.armed_ = false;
    fw.hal_.event("stop", -1, fw.hal_.now_us(), 0);
    fw.ack(MsgType::STOP, seq, AckStatus::OK);
  }
  void operator()(const proto::SetTelemetry& m) {
    if (m.rate_hz < 1 || m.rate_hz > proto::kTelemetryHzMax)
      return fw.ack(MsgType::SET_TELEMETRY, seq, AckStatus::BAD_VALUE);
    fw.telemetry_hz_ = m.rate_hz;
    fw.telemetry_task_.set_period(1000000u / m.rate_hz);
    fw.telemetry_task_.start(fw.hal_.now_us());
    fw.ack(MsgType::SET_TELEMETRY, seq, AckStatus::OK);
  }
  void operator()(const proto::CalTable& m) {
    if (m.target >= kNAxes + kNFsr || m.n_points > PiecewiseLinear::kMaxPoints)
      return fw.ack(MsgType::CAL_TABLE, seq, AckStatus::BAD_VALUE);
    PiecewiseLinear t;
    t.n = m.n_points;
    for (int k = 0; k < t.n; ++k) { t.x[k] = m.x[k]; t.y[k] = m.y[k]; }
    if (!t.valid() || (m.target < kNAxes && !fw.table_fits_motor(m.target, t)))
      return fw.ack(MsgType::CAL_TABLE, seq, AckStatus::BAD_VALUE);
    // Not under a running controller; a release (homing and a stalled release's ease
    // included) drives by position, so a table may arrive then (a host connecting after a
    // STOP or a reset).
    Mode mode = m.target < kNAxes ? fw.axes_[m.target].mode : Mode::OFF;
    if (mode == Mode::FORCE || mode == Mode::POSITION)
      return fw.ack(MsgType::CAL_TABLE, seq, AckStatus::BAD_STATE);
    fw.tables_[m.target] = t;
    fw.ack(MsgType::CAL_TABLE, seq, AckStatus::OK);
  }
  void operator()(const proto::CalRequest& m) {
    proto::CalData d;
    d.kind = m.kind;
    d.target = m.target;
    switch (proto::CalKind(m.kind)) {
      case proto::CalKind::TABLE_READ: {
        if (m.target >= kNAxes + kNFsr) break;
        const PiecewiseLinear& t = fw.tables_[m.target];
        d.count = uint8_t(2 * t.n);
        for (int k = 0; k < t.n; ++k) { d.values[k] = t.x[k]; d.values[t.n + k] = t.y[k]; }
        return fw.send(d);
      }
      case proto::CalKind::LOAD_CELL_SAMPLE: {
        float lc = 0;
        if (m.target >= kNAxes) break;
        if (!fw.hal_.load_cell_n(m.target, lc)) return fw.ack(MsgType::CAL_REQUEST, seq, AckStatus::UNSUPPORTED);
        const AxisState& a = fw.axes_[m.target];
        d.count = 3;
        d.values[0] = a.position; d.values[1] = a.current_a; d.values[2] = lc;
        return fw.send(d);
      }
      case proto::CalKind::FSR_SAMPLE: {
        if (m.target < proto::kCalTargetFsrFirst || m.target >= proto::kCalTargetFsrFirst + kNFsr) break;
        int j = m.target - proto::kCalTargetFsrFirst;
        d.count = 3;
        d.values[0] = float(fw.fsr_raw_[j]);
        d.values[1] = fw.fsr_us_[j];
        d.values[2] = fw.fsr_n_[j];
        return fw.send(d);
      }
    }
    fw.ack(MsgType::CAL_REQUEST, seq, AckStatus::BAD_VALUE);
  }
  void operator()(const proto::SimSet& m) {
    SimResult r = fw.hal_.sim_set(m.kind, m.target, m.value);
    fw.ack(MsgType::SIM_SET, seq,
           r == SimResult::OK ? AckStatus::OK
                              : (r == SimResult::BAD_VALUE ? AckStatus::BAD_VALUE : AckStatus::UNSUPPORTED));
  }
  void operator()(const proto::Ping& m) {
    proto::Pong p;
    p.nonce = m.nonce;
    p.time_us = fw.hal_.now_us();
    fw.send(p);
  }
  // Device-to-host messages never reach here (the receiver drops them as malformed).
  template <class Other> void operator()(const Other&) {}
};

void Firmware::on_rx(const uint8_t* data, size_t n) {
  rx_.feed(data, n, [this](uint16_t seq, const auto& msg) {
    Handler h{*this, seq};
    h(msg);
  });
}

void Firmware::poll() {
  uint64_t now = hal_.now_us();
  if (!started_) {
    started_ = true;
    control_task_.start(now);
    telemetry_task_.start(now);
    last_valid_us_ = now;
  }
  // The watchdog is checked on every call, not only at control ticks.
  if (armed_ && now - last_valid_us_ > uint64_t(proto::kHeartbeatTimeoutMs) * 1000u) {
    armed_ = false;
    release_all(proto::fault::HEARTBEAT_TIMEOUT);
    hal_.event("watchdog", -1, now, last_valid_us_);
  }
  if (control_task_.due(now)) control_tick(1.0f / params::kControlHz);
  if (telemetry_task_.due(now)) send_telemetry();
}

void Firmware::release_all(uint32_t fault) {
  latched_ |= fault;
  for (int i = 0; i < kNAxes; ++i)
    if (needs_release(i)) start_release(i);
}

// The gear does not back-drive: an OFF axis stays where it stopped, so it is released too
// unless it is open, or its release already stalled (a seized drive is not driven again).
// One not yet homed may be anywhere: it is released (homed) unless that stalled.
bool Firmware::needs_release(int i) const {
  const AxisState& a = axes_[i];
  if (a.mode == Mode::RELEASE) return false;
  if (a.mode != Mode::OFF) return true;
  if (!a.homed) return !(a.faults & proto::fault::STALL);
  if (a.rests_open) return false;
  float done = is_linear(i) ? safety.release_done_m : safety.release_done_rad;
  bool open = a.position <= params::kPositionMin[i] + done;
  return !open && !(a.faults & proto::fault::STALL);
}

bool Firmware::table_fits_motor(int i, const PiecewiseLinear& t) const {
  double nominal = is_linear(i) ? kNominalNPerA : kNominalNmPerA;
  double lo = nominal * safety.table_slope_low, hi = nominal * safety.table_slope_high;
  for (int k = 1; k < t.n; ++k) {  // in double: float differences of huge values overflow
    double slope = (double(t.y[k]) - t.y[k - 1]) / (double(t.x[k]) - t.x[k - 1]);
    if (!(slope >= lo && slope <= hi)) return false;
  }
  double first = (double(t.y[1]) - t.y[0]) / (double(t.x[1]) - t.x[0]);
  double at_zero = double(t.y[0]) - first * double(t.x[0]);
  return std::fabs(at_zero) <= safety.table_offset_share * force_limit(i);
}

void Firmware::start_release(int i) {
  AxisState& a = axes_[i];
  a.mode = Mode::RELEASE;
  a.release_target = a.position;
  a.stall_s = 0;
  a.homing_s = 0;
  a.easing = false;
  a.ease_then = EaseThen::OFF;
  a.rests_open = false;
  position_pid_[i].reset();
}

void Firmware::start_ease(int i, EaseThen then) {
  AxisState& a = axes_[i];
  a.easing = true;
  a.ease_then = then;
  a.ease_target = a.position + (is_linear(i) ? safety.ease_m : safety.ease_rad);
  a.easing_s = 0;
}

// One control tick of an ease: closing at ease_duty until ease_target or ease_s, then OFF
// (or what ease_then says); at once, and OFF, if the current sense is out of range (the
// drive's current is unknown).
float Firmware::ease(int i, float dt_s) {
  AxisState& a = axes_[i];
  a.easing_s += dt_s;
  if (a.position >= a.ease_target || a.easing_s >= safety.ease_s ||
      (a.faults & proto::fault::SENSOR_RANGE)) {
    EaseThen then = (a.faults & proto::fault::SENSOR_RANGE) ? EaseThen::OFF : a.ease_then;
    a.mode = Mode::OFF;
    a.easing = false;
    a.ease_then = EaseThen::OFF;
    hal_.event("eased", i, hal_.now_us(), uint64_t(a.easing_s * 1e6f));
    if (then == EaseThen::OPEN) start_release(i);
    if (then == EaseThen::REST_OPEN) a.rests_open = true;
    return 0;
  }
  return safety.ease_duty;
}

// One control tick of a homing release: opening at most release_duty; blocked at least
// stall_duty for home_stall_s is the open end stop, where the stroke starts (then an ease).
// Blocked means not moving while the winding draws at least home_current_share of the stall
// current of that duty: a drive without power (the motor supply off or still coming back
// after a brown-out, a driver in shutdown) does not move either, and must not be taken for
// the stop.
float Firmware::home(int i, float duty, float dt_s) {
  AxisState& a = axes_[i];
  duty = clampf(duty, -safety.release_duty, 0.0f);
  float slow = is_linear(i) ? safety.stall_speed_mps : safety.stall_speed_radps;
  float stalled_a = -duty * params::kSupplyV / kMotorResistanceOhm;
  bool pushing = -a.current_fast_a >= safety.home_current_share * stalled_a;
  bool blocked = -duty >= safety.stall_duty && std::fabs(a.speed) < slow && pushing;
  a.stall_s = blocked ? a.stall_s + dt_s : 0;
  a.homing_s += dt_s;
  if (a.stall_s >= safety.home_stall_s) {
    float scale = is_linear(i) ? kCountsPerM : kCountsPerRad;
    a.zero_counts = hal_.encoder_counts(i) - int32_t(std::lround(params::kPositionMin[i] * scale));
    a.homed = true;
    a.have_position = false;
    a.position = params::kPositionMin[i];
    a.speed = 0;
    a.stall_s = 0;
    hal_.event("homed", i, hal_.now_us(), 0);
    // Homing cannot tell the end stop from a finger that will not extend: it eases off
    // whichever stopped it, then opens as a homed release, which ends free of the end stop
    // (or, pressing the finger, eases again: control()).
    start_ease(i, EaseThen::OPEN);
    return 0;
  }
  float speed = is_linear(i) ? params::kLinearReleaseSpeedMps : params::kRotaryReleaseSpeedRadps;
  float stroke_s = (params::kPositionMax[i] - params::kPositionMin[i]) / speed;
  if (a.homing_s > stroke_s + safety.home_timeout_s) {  // moved on past a whole stroke
    a.faults |= proto::fault::STALL;
    a.stall_s = 0;
    a.mode = Mode::OFF;
    hal_.event("home_failed", i, hal_.now_us(), 0);
    return 0;
  }
  return duty;
}

void Firmware::sense(int i, float dt_s) {
  AxisState& a = axes_[i];
  float scale = is_linear(i) ? kCountsPerM : kCountsPerRad;
  float pos = float(hal_.encoder_counts(i) - a.zero_counts) / scale;
  if (a.have_position) {
    float v = (pos - a.position) / dt_s;
    a.speed += kSpeedSmoothing * (v - a.speed);
  }
  a.position = pos;
  a.have_position = true;
  uint16_t raw = hal_.current_adc(i);
  if (raw >= kAdcFullScale) a.faults |= proto::fault::SENSOR_RANGE;
  float amps = float(raw) * kAmpsPerCount;
  if (a.duty < 0) amps = -amps;  // VPROPI is unsigned: sign it by the drive direction
  a.current_a = float(filters_[i].step(amps));
  a.force = a.current_a >= 0 ? tables_[i].eval(a.current_a) : -tables_[i].eval(-a.current_a);
  // A reading at full scale is no current (SENSOR_RANGE handles it): the supervisor's filter
  // keeps what it had, so the fault is not also taken for an over-force.
  const float rc_s = 1.0f / (6.28318530718f * safety.over_force_cutoff_hz);
  if (raw < kAdcFullScale) a.current_fast_a += dt_s / (rc_s + dt_s) * (amps - a.current_fast_a);
  a.force_fast = a.current_fast_a >= 0 ? tables_[i].eval(a.current_fast_a)
                                       : -tables_[i].eval(-a.current_fast_a);
  a.force_now = raw >= kAdcFullScale ? 0.0f
                                     : (amps >= 0 ? tables_[i].eval(amps) : -tables_[i].eval(-amps));
}

float Firmware::control(int i, float dt_s) {
  AxisState& a = axes_[i];
  switch (a.mode) {
    case Mode::OFF:
      return 0;
    case Mode::FORCE: {
      float amps = tables_[i].inverse(a.setpoint);
      float ff = amps * kMotorResistanceOhm / params::kSupplyV;
      float auth = kCurrentAuthorityBase + kCurrentAuthorityShare * ff;
      float lo = ff - auth, hi = ff + auth;
      if (lo < kForceModeMinDuty) lo = kForceModeMinDuty;
      float cap = current_duty_limit(i, amps * (1.0f + params::kForceCurrentMargin));
      if (hi > cap) hi = cap;
      if (lo > hi) lo = hi;
      return current_pid_[i].update(amps, a.current_a, dt_s, ff, lo, hi);
    }
    case Mode::POSITION:
      return position_pid_[i].update(a.setpoint, a.position, dt_s, 0, -1, position_duty_limit(i));
    case Mode::RELEASE: {
      if (a.easing) return ease(i, dt_s);
      float speed = is_linear(i) ? params::kLinearReleaseSpeedMps : params::kRotaryReleaseSpeedRadps;
      a.release_target = a.release_target - speed * dt_s;
      // Not homed: the open end is where the drive stops moving (home), not a position.
      if (!a.homed) return position_pid_[i].update(a.release_target, a.position, dt_s, 0,
                                                    -safety.release_duty, 0);
      float lo = params::kPositionMin[i];
      if (a.release_target < lo) a.release_target = lo;
      float done = is_linear(i) ? safety.release_done_m : safety.release_done_rad;
      if (a.release_target <= lo && a.position <= lo + done) {
        hal_.event("released", i, hal_.now_us(), 0);
        // Still pushing open (the winding's current through the table; the last sample
        // too, which the filter lags): something short of the open end holds it, a finger
        // its homing zeroed in or one that stiffened since, or the glove's own end stop.
        // The gear would keep that push: ease off it, and rest there as open.
        float push = -std::fmin(a.force_fast, a.force_now);
        if (push > safety.release_push_share * force_limit(i)) {
          start_ease(i, EaseThen::REST_OPEN);
          return 0;
        }
        a.mode = Mode::OFF;
        return 0;
      }
      return position_pid_[i].update(a.release_target, a.position, dt_s, 0,
                                     -safety.release_duty, 0);
    }
  }
  return 0;
}

// The supervisor: applied to every duty after the controllers; the host cannot change it.
float Firmware::supervise(int i, float duty, float dt_s) {
  AxisState& a = axes_[i];
  if (a.mode == Mode::OFF) { a.stall_s = 0; return 0; }
  if (!armed_ && a.mode != Mode::RELEASE) { start_release(i); }
  if ((a.faults & proto::fault::SENSOR_RANGE) && a.mode != Mode::RELEASE) {
    hal_.event("sensor_range", i, hal_.now_us(), 0);  // current unknown: open
    start_release(i);
  }
  float lim = force_limit(i);
  if (a.force_fast > lim * safety.over_force_factor && !(a.faults & proto::fault::OVER_FORCE)) {
    a.faults |= proto::fault::OVER_FORCE;
    hal_.event("over_force", i, hal_.now_us(), 0);
    start_release(i);
  }
  if (!a.homed) return a.mode == Mode::RELEASE ? home(i, duty, dt_s) : 0.0f;
  float margin = is_linear(i) ? safety.position_margin_m : safety.position_margin_rad;
  if ((a.position > params::kPositionMax[i] + margin || a.position < params::kPositionMin[i] - margin) &&
      !(a.faults & proto::fault::OVER_POSITION)) {
    a.faults |= proto::fault::OVER_POSITION;
    hal_.event("over_position", i, hal_.now_us(), 0);
    if (a.mode != Mode::RELEASE) start_release(i);
  }
  if (a.mode == Mode::RELEASE)
    duty = a.easing ? clampf(duty, 0.0f, safety.ease_duty) : clampf(duty, -safety.release_duty, 0.0f);
  duty = clampf(duty, -1.0f, duty_cap(i));
  if (a.position >= params::kPositionMax[i] && duty > 0) duty = 0;
  if (a.position <= params::kPositionMin[i] && duty < 0) duty = 0;
  // Stall: driven hard, not moving, for stall_time_s (force mode holds a stall by design
  // unless its current stays far below the target, i.e. the motor is not pushing).
  float slow = is_linear(i) ? safety.stall_speed_mps : safety.stall_speed_radps;
  bool driven = std::fabs(duty) >= safety.stall_duty && std::fabs(a.speed) < slow;
  if (a.mode == Mode::FORCE) {
    float want = tables_[i].inverse(a.setpoint);
    driven = driven && a.current_a < 0.3f * want;
  }
  a.stall_s = driven ? a.stall_s + dt_s : 0;
  if (a.stall_s >= safety.stall_time_s) {
    a.faults |= proto::fault::STALL;
    hal_.event("stall", i, hal_.now_us(), 0);
    a.stall_s = 0;
    if (a.mode == Mode::RELEASE) { start_ease(i); return 0; }
    start_release(i);
    return 0;
  }
  return duty;
}

void Firmware::control_tick(float dt_s) {
  ++ticks_;
  for (int i = 0; i < kNAxes; ++i) sense(i, dt_s);
  for (int j = 0; j < kNFsr; ++j) {
    fsr_raw_[j] = hal_.fsr_adc(j);
    if (fsr_raw_[j] >= kAdcFullScale) latched_ |= proto::fault::SENSOR_RANGE;  // shorted FSR
    fsr_us_[j] = fsr_circuit_.conductance_us(fsr_raw_[j]);
    float f = tables_[kNAxes + j].eval(fsr_us_[j]);
    fsr_n_[j] = f < 0 ? 0 : f;
  }
  for (int i = 0; i < kNAxes; ++i) {
    AxisState& a = axes_[i];
    float duty = supervise(i, control(i, dt_s), dt_s);
    a.duty = duty;
    hal_.drive(i, duty, a.mode != Mode::OFF);
  }
}

void Firmware::send_telemetry() {
  proto::Telemetry t;
  t.time_us = hal_.now_us();
  bool releasing = false;
  for (const AxisState& a : axes_) releasing = releasing || a.mode == Mode::RELEASE;
  t.state = uint8_t(armed_ ? proto::State::ARMED : (releasing ? proto::State::RELEASING : proto::State::DISARMED));
  t.faults = faults();
  t.last_cmd_seq = last_cmd_seq_;
  t.last_rx_seq = rx_.seq().last();
  for (int i = 0; i < kNAxes; ++i) {
    const AxisState& a = axes_[i];
    t.mode[i] = uint8_t(a.mode);
    t.position[i] = a.position;
    t.current_a[i] = a.current_a;
    t.force[i] = a.force;
    t.speed[i] = a.speed;
  }
  for (int j = 0; j < kNFsr; ++j) { t.fsr_raw[j] = fsr_raw_[j]; t.fsr_n[j] = fsr_n_[j]; }
  const proto::LinkStats& s = rx_.stats();
  t.rx_frames = s.rx_frames;
  t.drop_crc = s.drop_crc;
  t.drop_malformed = s.drop_malformed;
  t.drop_oversized = s.drop_oversized;
  t.drop_replayed = s.drop_replayed;
  uint32_t over = control_task_.overruns();
  t.overruns = uint16_t(over > 0xFFFF ? 0xFFFF : over);
  send(t);
}

void Firmware::ack(MsgType type, uint16_t seq, AckStatus status) {
  proto::Ack a;
  a.acked_type = uint8_t(type);
  a.acked_seq = seq;
  a.status = uint8_t(status);
  send(a);
}

template <class Msg>
void Firmware::send(const Msg& m) {
  uint8_t buf[proto::kMaxWireBytes];
  size_t n = proto::build_frame(m, tx_seq_++, buf, sizeof(buf));
  if (n) hal_.write(buf, n);
}

}  // namespace exo
