// Signal processing and control blocks: Butterworth low-pass as second-order sections,
// PID with anti-windup, piecewise-linear calibration tables, FSR conversion, fixed-rate tasks.
#pragma once
#include <cmath>
#include <cstddef>
#include <cstdint>

namespace exo {

// One second-order section, Direct Form II transposed. A first-order section has b2 = a2 = 0.
struct Biquad {
  double b0 = 1, b1 = 0, b2 = 0, a1 = 0, a2 = 0;
  double z1 = 0, z2 = 0;
  double step(double x) {
    double y = b0 * x + z1;
    z1 = b1 * x - a1 * y + z2;
    z2 = b2 * x - a2 * y;
    return y;
  }
};

// Butterworth low-pass of order <= 8: analog prototype poles, prewarped bilinear transform,
// conjugate pairs grouped into sections, unity gain at DC (as scipy.signal.butter).
class Butterworth {
 public:
  static constexpr int kMaxOrder = 8;
  static constexpr int kMaxSections = (kMaxOrder + 1) / 2;
  Butterworth() = default;
  Butterworth(int order, double cutoff_hz, double sample_hz) { design(order, cutoff_hz, sample_hz); }
  bool design(int order, double cutoff_hz, double sample_hz);
  double step(double x);
  // Sets the state to the steady state of a constant input x (no start-up transient).
  void prime(double x);
  void reset();
  int sections() const { return n_sections_; }
  const Biquad& section(int i) const { return sos_[i]; }

 private:
  Biquad sos_[kMaxSections];
  int n_sections_ = 0;
};

struct PidGains {
  float kp = 0, ki = 0, kd = 0;
};

// PID with derivative on the measurement and conditional integration (the integrator holds
// while the output is saturated in the direction of the error).
class Pid {
 public:
  explicit Pid(PidGains g = {}) : g_(g) {}
  float update(float setpoint, float measured, float dt_s, float feedforward, float lo, float hi);
  void reset() { integral_ = 0; have_prev_ = false; }
  float integral() const { return integral_; }
  const PidGains& gains() const { return g_; }

 private:
  PidGains g_;
  float integral_ = 0;
  float prev_measured_ = 0;
  bool have_prev_ = false;
};

// y(x) through points with strictly increasing x and y (so it inverts); linear beyond the ends.
struct PiecewiseLinear {
  static constexpr int kMaxPoints = 16;
  int n = 0;
  float x[kMaxPoints] = {};
  float y[kMaxPoints] = {};
  bool valid() const;
  float eval(float v) const { return interp(x, y, v); }
  float inverse(float v) const { return interp(y, x, v); }
  static PiecewiseLinear line(float slope);

 private:
  float interp(const float* xs, const float* ys, float v) const;
};

// FSR-402 on a voltage divider (supply, pull-down, ADC): raw count -> conductance (uS).
struct FsrCircuit {
  float supply_v, pulldown_ohm, adc_ref_v;
  int adc_bits;
  float conductance_us(uint16_t raw) const {
    float full = float((1u << adc_bits) - 1u);
    float v = float(raw) / full * adc_ref_v;
    if (v <= 0.0f) return 0.0f;
    if (v >= supply_v) v = supply_v * 0.9999f;
    float r_fsr = pulldown_ohm * (supply_v - v) / v;
    return 1e6f / r_fsr;
  }
};

// Fixed-rate task: due() once per period; a late caller runs once and counts the overrun.
class PeriodicTask {
 public:
  PeriodicTask(uint64_t period_us = 10000) : period_us_(period_us) {}
  void set_period(uint64_t period_us) { period_us_ = period_us; }
  uint64_t period_us() const { return period_us_; }
  void start(uint64_t now_us) { next_us_ = now_us + period_us_; }
  bool due(uint64_t now_us) {
    if (now_us < next_us_) return false;
    next_us_ += period_us_;
    if (now_us >= next_us_) { ++overruns_; next_us_ = now_us + period_us_; }
    return true;
  }
  uint32_t overruns() const { return overruns_; }

 private:
  uint64_t period_us_;
  uint64_t next_us_ = 0;
  uint32_t overruns_ = 0;
};

}  // namespace exo
