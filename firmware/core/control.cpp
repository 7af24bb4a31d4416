#include "control.hpp"

#include <complex>

namespace exo {

bool Butterworth::design(int order, double cutoff_hz, double sample_hz) {
  n_sections_ = 0;
  if (order < 1 || order > kMaxOrder || !(cutoff_hz > 0) || !(cutoff_hz < sample_hz / 2)) return false;
  const double pi = 3.14159265358979323846;
  const double fs2 = 2.0 * sample_hz;
  const double wa = fs2 * std::tan(pi * cutoff_hz / sample_hz);  // prewarped analog cutoff
  // Left-half-plane prototype poles p_k = exp(j pi (2k + n + 1) / (2n)); take those with
  // Im >= 0 (one of each conjugate pair, plus the real pole of an odd order).
  for (int k = 0; k < order; ++k) {
    std::complex<double> p = std::polar(1.0, pi * (2.0 * k + order + 1) / (2.0 * order));
    if (p.imag() < -1e-12) continue;
    std::complex<double> s = wa * p;
    std::complex<double> z = (fs2 + s) / (fs2 - s);
    Biquad q;
    if (std::abs(p.imag()) < 1e-12) {  // real pole: first-order section, zero at z = -1
      q.a1 = -z.real();
      q.a2 = 0;
      double g = (1.0 + q.a1) / 2.0;
      q.b0 = g; q.b1 = g; q.b2 = 0;
    } else {  // conjugate pair: double zero at z = -1
      q.a1 = -2.0 * z.real();
      q.a2 = std::norm(z);
      double g = (1.0 + q.a1 + q.a2) / 4.0;
      q.b0 = g; q.b1 = 2 * g; q.b2 = g;
    }
    sos_[n_sections_++] = q;
  }
  return true;
}

double Butterworth::step(double x) {
  for (int i = 0; i < n_sections_; ++i) x = sos_[i].step(x);
  return x;
}

void Butterworth::prime(double x) {
  // Unity DC gain per section: each section's steady state with input x has output x.
  for (int i = 0; i < n_sections_; ++i) {
    Biquad& q = sos_[i];
    q.z2 = q.b2 * x - q.a2 * x;
    q.z1 = q.b1 * x - q.a1 * x + q.z2;
  }
}

void Butterworth::reset() {
  for (int i = 0; i < n_sections_; ++i) sos_[i].z1 = sos_[i].z2 = 0;
}

float Pid::update(float setpoint, float measured, float dt_s, float feedforward, float lo, float hi) {
  float e = setpoint - measured;
  float d = 0;
  if (have_prev_ && dt_s > 0) d = -g_.kd * (measured - prev_measured_) / dt_s;
  prev_measured_ = measured;
  have_prev_ = true;
  float unsat = feedforward + g_.kp * e + integral_ + d;
  bool push_hi = unsat >= hi && e > 0;
  bool push_lo = unsat <= lo && e < 0;
  if (!push_hi && !push_lo) integral_ += g_.ki * e * dt_s;
  // The integrator alone never exceeds the output range.
  float span = hi - lo;
  if (integral_ > span) integral_ = span;
  if (integral_ < -span) integral_ = -span;
  float u = feedforward + g_.kp * e + integral_ + d;
  if (u > hi) u = hi;
  if (u < lo) u = lo;
  return u;
}

bool PiecewiseLinear::valid() const {
  if (n < 2 || n > kMaxPoints) return false;
  for (int i = 0; i < n; ++i) {
    if (!std::isfinite(x[i]) || !std::isfinite(y[i])) return false;
    if (i > 0 && (!(x[i] > x[i - 1]) || !(y[i] > y[i - 1]))) return false;
  }
  return true;
}

PiecewiseLinear PiecewiseLinear::line(float slope) {
  PiecewiseLinear t;
  t.n = 2;
  t.x[0] = 0; t.y[0] = 0;
  t.x[1] = 1; t.y[1] = slope;
  return t;
}

float PiecewiseLinear::interp(const float* xs, const float* ys, float v) const {
  int i = 1;
  while (i < n - 1 && v > xs[i]) ++i;
  float t = (v - xs[i - 1]) / (xs[i] - xs[i - 1]);
  return ys[i - 1] + t * (ys[i] - ys[i - 1]);
}

}  // namespace exo
