// The glove's actuator model, the one every path uses: per actuator a DC motor (back-EMF,
// winding resistance, Coulomb friction) driving a lead screw (or the thenar gear), with current
// and FSR sensing. Its load is the MuJoCo hand and object (firmware/rig, the simulation and the
// physics emulator) or, for calibration benches, a spring-damper that engages after free
// travel, with hard end stops (step). Its current-to-force relation is the
// hidden ground truth a calibration must recover; sensors add realistic noise.
#pragma once
#include <cmath>
#include <cstdint>
#include <random>

#include "../core/board.hpp"

namespace exo::emu {

struct AxisPlant {
  // Parameters (SI; linear axes in m, N; the CMC axis in rad, N*m).
  double speed_noload = 0;     // at 12 V
  double i_stall = kMotorStallCurrentA;
  double force_per_amp = 0;    // true gain (hidden), differs from the firmware's nominal
  double force_quadratic = 0;  // true nonlinearity, per A
  double i_friction = 0.02;    // Coulomb friction, as a current
  double mass = 0;             // reflected inertia (kg or kg m^2)
  double contact_at = 0;       // finger/object engages here
  double contact_k = 0;        // stiffness after contact
  double contact_c = 0;        // damping after contact
  double pos_max = 0;          // mechanical end stop (closing)
  double open_at = 0;          // where opening stops: the end stop, or a finger that will not
                               // extend (a test sets it above 0, with its stiffness in stop_k)
  double stop_k = 0;
  bool sense_stuck_high = false;  // fault injection: VPROPI shorted to the rail
  bool jammed = false;            // fault injection: the lead screw seized where it is
  bool self_locking = false;      // the drive: a load never drives the motor (step)
  // State.
  double x = 0, v = 0, amps = 0, load = 0;
  double open_push = 0;        // what presses against opening's stop (>= 0)

  double true_force(double i) const {
    double a = std::fabs(i);
    double f = force_per_amp * (a + force_quadratic * a * a);
    return i < 0 ? -f : f;
  }
  // The motor and lead screw at nut speed v: sets the winding current and returns the force
  // on the nut (drive less Coulomb friction). The load on the nut is whoever pushes back: the
  // spring below (step) or the MuJoCo hand and object (firmware/rig).
  double motor_force(double duty, bool enable, double v_nut) {
    double volts = enable ? duty * params::kSupplyV : 0.0;
    double kv = params::kSupplyV / speed_noload;
    double r = params::kSupplyV / i_stall;
    if (jammed) {  // locked rotor: no motion, stall current for the applied voltage
      amps = enable ? volts / r : 0.0;
      return 0.0;
    }
    amps = enable ? (volts - kv * v_nut) / r : 0.0;
    double fric = force_per_amp * i_friction * std::tanh(v_nut / (0.02 * speed_noload));
    return true_force(amps) - fric;
  }
  // The speed the motor turns free at `duty` (its back-EMF equal to the drive).
  double free_speed(double duty) const { return duty * speed_noload; }
  // What a locked rotor at `duty` pushes the nut with.
  double stall_force(double duty) const { return true_force(duty * i_stall); }
  // A locked rotor's winding current at `duty` (sets `amps`, as motor_force does).
  void stall(double duty) { amps = duty * i_stall; }
  // Back-EMF as a damping on the nut (N per m/s, or N*m per rad/s): d(motor_force)/dv.
  double emf_damping() const {
    double kv = params::kSupplyV / speed_noload;
    double r = params::kSupplyV / i_stall;
    return force_per_amp * kv / r;
  }
  // The calibration rig: the finger is a spring-damper that engages at contact_at, with hard
  // end stops; integrates the nut for dt. Unpowered the gear holds the nut. Powered, a load
  // may drive the motor back, or, `self_locking` (the real 1000:1 gear and lead screw), not:
  // the nut then moves only the way its motor drives it, no faster than the motor turns free,
  // and a load the motor cannot move locks the screw where it stands, the motor's current a
  // locked rotor's (as `firmware/rig`'s drive_self_locking on the hand).
  void step(double duty, bool enable, double dt) {
    double drive = motor_force(duty, enable, v);
    if (jammed) {
      v = 0;
      load = x > contact_at ? contact_k * (x - contact_at) : 0.0;
      return;
    }
    load = 0;
    if (x > contact_at) load = std::fmax(0.0, contact_k * (x - contact_at) + contact_c * v);
    double stop = 0;
    if (x > pos_max) stop = stop_k * (x - pos_max) + 50.0 * contact_c * v;
    if (x < open_at) stop = stop_k * (x - open_at) + 50.0 * contact_c * v;
    open_push = x < open_at ? std::fmax(0.0, -stop) : 0.0;
    // Unpowered, the 1000:1 gear and lead screw do not back-drive.
    double a = (drive - load - stop) / mass;
    if (!enable) { v = 0; return; }
    double v_next = v + a * dt;
    if (self_locking) {
      const double dir = duty > 0 ? 1.0 : (duty < 0 ? -1.0 : 0.0);
      if (dir * v_next <= 0) {  // no drive, or pushed back against it: the screw locks
        v = 0;
        stall(duty);
        return;
      }
      if (dir * v_next > dir * free_speed(duty)) v_next = free_speed(duty);  // pulled along
    }
    v = v_next;
    x += v * dt;
  }
};

struct PlantConfig {
  double object_at = 0.6;  // contact at this fraction of the stroke range
  uint32_t seed = 1;
  double current_noise_a = 0.004;
  double fsr_noise = 0.01;  // relative
  bool self_locking = false;  // every axis's drive (AxisPlant::step)
};

class Plant {
 public:
  explicit Plant(const PlantConfig& cfg) : cfg_(cfg), rng_(cfg.seed) {
    std::normal_distribution<double> spread(0.0, 0.05);
    for (int i = 0; i < kNAxes; ++i) {
      AxisPlant& p = axes_[i];
      bool lin = is_linear(i);
      p.speed_noload = lin ? params::kLinearSpeedMaxMps : params::kRotarySpeedMaxRadps;
      double nominal = lin ? kNominalNPerA : kNominalNmPerA;
      p.force_per_amp = nominal * (1.0 + spread(rng_));
      p.force_quadratic = 0.15 + spread(rng_);
      p.pos_max = params::kPositionMax[i] + (lin ? 0.0008 : 0.05);
      p.contact_at = cfg.object_at * params::kPositionMax[i];
      p.contact_k = lin ? 4000.0 : 2.0;       // 4 N/mm; 2 N*m/rad
      p.contact_c = lin ? 50.0 : 0.02;
      p.stop_k = lin ? 50000.0 : 50.0;
      p.mass = lin ? 20.0 : 0.005;
      p.self_locking = cfg.self_locking;
    }
  }
  AxisPlant& axis(int i) { return axes_[i]; }
  const AxisPlant& axis(int i) const { return axes_[i]; }
  // Whether the object lies in this digit's way (at --object-at) or it closes freely.
  void set_object_in_way(int i, bool in_way) {
    axes_[i].contact_at = in_way ? cfg_.object_at * params::kPositionMax[i] : HUGE_VAL;
  }
  void step(double dt) {
    for (int i = 0; i < kNAxes; ++i) axes_[i].step(duty_[i], enable_[i], dt);
  }
  void drive(int i, float duty, bool enable) { duty_[i] = duty; enable_[i] = enable; }
  float duty(int i) const { return duty_[i]; }
  bool enabled(int i) const { return enable_[i]; }
  // The count at the nut's true position (0 at the open end): what a board homes towards.
  int32_t encoder(int i) const {
    double scale = is_linear(i) ? kCountsPerM : kCountsPerRad;
    return int32_t(std::floor(axes_[i].x * scale));
  }
  // As the board's quadrature encoders count: from where power_up() found the nut.
  void power_up() { for (int i = 0; i < kNAxes; ++i) counts_at_power_up_[i] = encoder(i); }
  int32_t encoder_since_power_up(int i) const { return encoder(i) - counts_at_power_up_[i]; }
  uint16_t current_adc(int i) {
    if (axes_[i].sense_stuck_high) return kAdcFullScale;
    std::normal_distribution<double> n(0.0, cfg_.current_noise_a);
    double a = std::fabs(axes_[i].amps) + n(rng_);
    return adc(a / kAmpsPerCount);
  }
  // R(p) of Eq. 18 at the axis' stroke, interpolated from the generated kinematics table.
  double force_ratio(int axis) const {
    const int n = params::kForceRatioSamples;
    double u = axes_[axis].x / params::kPositionMax[axis] * (n - 1);
    if (!(u > 0)) u = 0;
    if (u > n - 1) u = n - 1;
    int k = int(u);
    if (k >= n - 1) k = n - 2;
    double t = u - k;
    return params::kForceRatio[axis][k] * (1 - t) + params::kForceRatio[axis][k + 1] * t;
  }
  // Fingertip force: actuator load through the linkage (Eq. 18), or a calibration weight
  // placed on the sensor.
  double fingertip_n(int sensor) const {
    if (weight_g_[sensor] > 0) return weight_g_[sensor] * 9.80665e-3;  // standard gravity
    int axis = sensor;  // thumb FSR on the thumb digit, index FSR on the index digit
    return axes_[axis].load * force_ratio(axis);
  }
  uint16_t fsr_adc(int sensor) { return fsr_adc_at(sensor, fingertip_n(sensor)); }
  // The FSR's reading with force f on it (the rig passes MuJoCo's fingertip contact force).
  uint16_t fsr_adc_at(int sensor, double f) {
    if (fsr_stuck_high_[sensor]) return kAdcFullScale;  // fault injection: FSR shorted
    std::normal_distribution<double> n(0.0, cfg_.fsr_noise);
    // Hidden FSR truth: conductance rises a little faster than linearly with force.
    double g_us = f <= kFsrBreakN ? 0.0 : true_fsr_us(f) * (1.0 + n(rng_));
    if (g_us <= 0) return adc(0);
    double r = 1e6 / g_us;
    double v = params::kFsrSupplyV * params::kFsrPulldownOhm / (params::kFsrPulldownOhm + r);
    return adc(v / params::kAdcRefV * kAdcFullScale);
  }
  // Load cell at the fingertip at angle theta: Eq. 18 (F_lc = F_m R(p) cos theta) for the
  // digits, Eq. 19 (tau = F_lc cos theta r) for the thumb CMC.
  double load_cell_n(int axis) {
    std::normal_distribution<double> n(0.0, kLoadCellNoiseN);
    double c = std::cos(load_cell_angle_[axis]);
    double f = is_linear(axis) ? axes_[axis].load * force_ratio(axis) * c
                               : axes_[axis].load / (kCmcLeverM * (c > 0.05 ? c : 0.05));
    return f + n(rng_);
  }
  // Thumb CMC lever: the rotary maximum (0.35 N*m) gives the 4.07 N of Sec. 3.2 at the
  // fingertip.
  static constexpr double kCmcLeverM = params::kRotaryTorqueMaxNm / 4.07;
  // Hidden FSR truth: conductance (uS) = kFsrUsPerN F (1 + kFsrCurvaturePerN F) above the
  // break force; load-cell noise (N rms).
  static constexpr double kFsrUsPerN = 70.0;
  static constexpr double kFsrCurvaturePerN = 0.08;
  static constexpr double kFsrBreakN = 0.05;
  static constexpr double kLoadCellNoiseN = 0.01;
  static double true_fsr_us(double f) { return kFsrUsPerN * f * (1.0 + kFsrCurvaturePerN * f); }
  const PlantConfig& config() const { return cfg_; }
  // Restarts the sensor noise (a new episode with its own seed; the plant's constants stay).
  void reseed(uint32_t seed) { rng_.seed(seed); }
  void set_weight_g(int sensor, double g) { weight_g_[sensor] = g; }
  void set_load_cell_angle(int axis, double rad) { load_cell_angle_[axis] = rad; }
  void set_fsr_stuck_high(int sensor, bool on) { fsr_stuck_high_[sensor] = on; }

 private:
  static uint16_t adc(double counts) {
    if (counts <= 0) return 0;
    if (counts >= kAdcFullScale) return kAdcFullScale;
    return uint16_t(std::lround(counts));
  }
  PlantConfig cfg_;
  std::mt19937 rng_;
  AxisPlant axes_[kNAxes];
  int32_t counts_at_power_up_[kNAxes] = {};
  float duty_[kNAxes] = {};
  bool enable_[kNAxes] = {};
  double weight_g_[kNFsr] = {};
  double load_cell_angle_[kNAxes] = {};
  bool fsr_stuck_high_[kNFsr] = {};
};

}  // namespace exo::emu
