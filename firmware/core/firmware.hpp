// The firmware core: fixed-rate control (PID current and position loops), sensing (filtered
// current, force from calibration, FSRs), the protocol session and the safety supervisor.
// Portable C++17: no Arduino headers; the board binds it through exo::Hal.
#pragma once
#include <cstddef>
#include <cstdint>

#include "board.hpp"
#include "control.hpp"
#include "framing.hpp"

namespace exo {

using proto::Mode;

// HELLO_REPLY's firmware version, stored with each calibration and session: raised for each
// change a host or a clinic's records must tell apart. 1.1.0: homes each actuator before it
// trusts a position (FORCE and POSITION refused until then), opens with at most release_duty
// and eases off a blocked release. 1.2.0: a homing eases off what stopped it, then opens;
// a release that ends still pushing open eases off and rests there.
constexpr uint8_t kFirmwareVersion[3] = {1, 2, 0};

// Supervisor thresholds. Force and position limits come from glove_params (generated).
struct SafetyConfig {
  float over_force_factor = 1.2f;        // measured force above limit x this: OVER_FORCE
  // ... measured through a first-order low-pass at this cutoff (no step overshoot), not the
  // control loop's 2 Hz Butterworth, whose ~13 % overshoot on a step is not a force.
  float over_force_cutoff_hz = 5.0f;
  float duty_cap_force_factor = 1.0f;    // closing duty capped at the stall duty of limit x this
  float position_margin_m = 0.0005f;     // beyond the stroke range by this: OVER_POSITION
  float position_margin_rad = 0.03f;
  float stall_duty = 0.25f;              // driven at least this hard ...
  float stall_speed_mps = 0.0002f;       // ... and slower than this (rotary: rad/s below)
  float stall_speed_radps = 0.01f;
  float stall_time_s = 1.0f;             // ... for this long: STALL
  float release_done_m = 0.0003f;        // release ends within this of the open end
  float release_done_rad = 0.02f;
  // A release opens with at most this duty (the winding's stall force at it: 10 N on a
  // digit's nut): a finger that will not extend (a contracture) is not pushed open with the
  // motor's whole 25 N.
  float release_duty = 0.4f;
  // A homed release that stalls short of the open end (a finger that will not extend, a
  // seized screw) eases back ease_m (rotary: ease_rad) towards closing at ease_duty, for at
  // most ease_s: the gear does not back-drive, so OFF where it stalled would keep on the
  // finger the push it reached (up to release_duty's 10 N).
  float ease_m = 0.001f;
  float ease_rad = 0.05f;
  float ease_duty = 0.2f;
  float ease_s = 0.5f;
  // A homed release that reaches its open end still pushing open above this share of the
  // force limit (a finger stops it within release_done of where it homed) eases too.
  float release_push_share = 0.15f;
  // Homing (an axis whose open end is not known since power-up) is its release, ended
  // where the drive, at least stall_duty and drawing home_current_share of that duty's
  // stall current, stops moving for home_stall_s: the open end stop, the stroke's start.
  // It then eases as a stalled release does (what stopped it may be a finger, not the end
  // stop) and opens as a homed release. Longer than the stroke at the release speed plus
  // home_timeout_s without a stop: STALL.
  float home_stall_s = 0.3f;
  float home_current_share = 0.5f;
  float home_timeout_s = 2.0f;
  // An actuator's table sets its duty cap and over-force trip, so one that under-reads the
  // motor (a current in mA, an FSR table sent to an actuator) would switch both off. Every
  // segment's slope lies within [low, high] x the nominal motor's, its reading at 0 A within
  // offset_share x the force limit of zero, or CAL_TABLE is refused (BAD_VALUE). This
  // catches a wrong table, not a poor calibration: a table a quarter under a motor 10 %
  // strong still lets the cap reach 1.5 x the limit.
  float table_slope_low = 0.75f;
  float table_slope_high = 3.0f;
  float table_offset_share = 0.15f;
};

// What an ease ends in: OFF (a stalled release), a homed release (a homing's ease) or OFF
// resting open (a release that ended still pushing).
enum class EaseThen : uint8_t { OFF, OPEN, REST_OPEN };

struct AxisState {
  Mode mode = Mode::OFF;
  float setpoint = 0;        // clamped, SI
  float position = 0;        // m or rad
  float speed = 0;           // m/s or rad/s
  float current_a = 0;       // filtered, signed by drive direction
  float force = 0;           // N or N*m from the calibration table
  float current_fast_a = 0;  // the supervisor's current: first-order low-pass, signed
  float force_fast = 0;      // the supervisor's force: current_fast_a through the table
  float force_now = 0;       // the last current sample through the table (ARM: cause gone?)
  float duty = 0;
  float release_target = 0;
  float stall_s = 0;
  float homing_s = 0;        // time in the current homing release
  bool easing = false;       // a stalled release backing off its push (mode stays RELEASE)
  float ease_target = 0;     // where the ease ends (m or rad)
  float easing_s = 0;        // time in the ease
  uint32_t faults = 0;       // latched per axis
  bool have_position = false;
  bool homed = false;        // position is from the open end stop (else from power-up)
  bool rests_open = false;   // OFF where a release that ended pushing eased: counts as open
  EaseThen ease_then = EaseThen::OFF;  // what follows the ease
  int32_t zero_counts = 0;   // the encoder's count at the open end
};

class Firmware {
 public:
  Firmware(Hal& hal, const char* device_id, uint32_t boot_id);
  // Bytes from the host (serial receive). Frames are handled at once.
  void on_rx(const uint8_t* data, size_t n);
  // Call as often as possible: runs the control tick and telemetry when due.
  void poll();

  bool armed() const { return armed_; }
  const AxisState& axis(int i) const { return axes_[i]; }
  uint32_t faults() const;
  const proto::LinkStats& link_stats() const { return rx_.stats(); }
  uint16_t telemetry_hz() const { return telemetry_hz_; }
  const PiecewiseLinear& table(int target) const { return tables_[target]; }
  uint32_t control_ticks() const { return ticks_; }
  uint32_t control_overruns() const { return control_task_.overruns(); }
  float fsr_force_n(int j) const { return fsr_n_[j]; }
  SafetyConfig safety;

 private:
  struct Handler;
  friend struct Handler;
  void control_tick(float dt_s);
  void sense(int i, float dt_s);
  float control(int i, float dt_s);
  float supervise(int i, float duty, float dt_s);
  void release_all(uint32_t fault);
  bool needs_release(int i) const;
  bool table_fits_motor(int i, const PiecewiseLinear& t) const;
  void start_release(int i);
  float home(int i, float duty, float dt_s);
  void start_ease(int i, EaseThen then = EaseThen::OFF);
  float ease(int i, float dt_s);
  void send_telemetry();
  void ack(proto::MsgType type, uint16_t seq, proto::AckStatus status);
  template <class Msg> void send(const Msg& m);
  float force_limit(int i) const;
  float duty_cap(int i) const;
  float position_duty_limit(int i) const;
  float current_duty_limit(int i, float amps) const;

  Hal& hal_;
  char device_id_[proto::kDeviceIdBytes] = {};
  uint32_t boot_id_;
  proto::Receiver rx_{true};
  uint16_t tx_seq_ = 0;
  PeriodicTask control_task_;
  PeriodicTask telemetry_task_;
  uint16_t telemetry_hz_;
  bool started_ = false;
  bool session_ = false;      // the last HELLO had our protocol version (ARM needs it)
  bool hello_seen_ = false;   // a session opened since boot (else the RESET fault)
  bool armed_ = false;
  uint64_t last_valid_us_ = 0;
  uint16_t last_cmd_seq_ = 0;
  uint32_t latched_ = 0;      // device-wide latched faults
  uint32_t ticks_ = 0;
  AxisState axes_[kNAxes];
  Butterworth filters_[kNAxes];
  Pid current_pid_[kNAxes];
  Pid position_pid_[kNAxes];
  PiecewiseLinear tables_[kNAxes + kNFsr];
  uint16_t fsr_raw_[kNFsr] = {};
  float fsr_n_[kNFsr] = {};
  float fsr_us_[kNFsr] = {};
  FsrCircuit fsr_circuit_;
};

}  // namespace exo
