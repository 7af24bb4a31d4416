// Butterworth design, PID step responses and anti-windup, calibration tables, FSR, scheduler.
#include <cmath>
#include <complex>

#include "check.hpp"
#include "control.hpp"
#include "generated/glove_params.hpp"

using namespace exo;

static double gain_at(const Butterworth& f, double hz, double fs) {
  std::complex<double> z = std::polar(1.0, 2 * 3.14159265358979 * hz / fs), h = 1.0;
  for (int i = 0; i < f.sections(); ++i) {
    const Biquad& q = f.section(i);
    h *= (q.b0 + q.b1 / z + q.b2 / (z * z)) / (1.0 + q.a1 / z + q.a2 / (z * z));
  }
  return std::abs(h);
}

TEST(butterworth_paper_filter_shape) {
  Butterworth f(params::kCurrentFilterOrder, params::kCurrentFilterCutoffHz, params::kControlHz);
  CHECK(f.sections() == 3);
  CHECK_NEAR(gain_at(f, 0.0, 100), 1.0, 1e-12);
  CHECK_NEAR(gain_at(f, 2.0, 100), std::sqrt(0.5), 1e-9);  // -3 dB at the cutoff
  CHECK(gain_at(f, 10.0, 100) < 1e-3);                       // 5th order: ~100 dB/decade
  for (int i = 0; i < f.sections(); ++i) CHECK(std::fabs(f.section(i).a2) < 1.0);  // stable
}

TEST(butterworth_step_settles_to_input_and_prime_skips_transient) {
  Butterworth f(5, 2.0, 100.0);
  double y = 0;
  for (int i = 0; i < 300; ++i) y = f.step(0.4);
  CHECK_NEAR(y, 0.4, 1e-5);
  Butterworth g(5, 2.0, 100.0);
  g.prime(0.25);
  CHECK_NEAR(g.step(0.25), 0.25, 1e-12);
}

TEST(butterworth_rejects_bad_designs) {
  Butterworth f;
  CHECK(!f.design(0, 2, 100));
  CHECK(!f.design(5, 60, 100));
  CHECK(!f.design(9, 2, 100));
}

// First-order plant y' = (K u - y) / tau under PI control.
TEST(pid_step_response_reaches_setpoint_without_steady_error) {
  Pid pid({2.0f, 8.0f, 0.0f});
  float y = 0, dt = 0.01f;
  float peak = 0;
  for (int i = 0; i < 500; ++i) {
    float u = pid.update(1.0f, y, dt, 0, -1, 1);
    y += dt * (2.0f * u - y) / 0.3f;
    peak = std::fmax(peak, y);
  }
  CHECK_NEAR(y, 1.0, 1e-3);
  CHECK(peak < 1.25f);
}

TEST(pid_anti_windup_limits_overshoot_after_saturation) {
  // The plant can only reach the setpoint slowly; a naive integrator would wind up.
  Pid pid({1.0f, 20.0f, 0.0f});
  float y = 0, dt = 0.01f, peak = 0;
  for (int i = 0; i < 1500; ++i) {
    float u = pid.update(1.5f, y, dt, 0, -1, 1);
    y += dt * (2.0f * u - y) / 2.0f;  // needs u = 0.75 at steady state
    peak = std::fmax(peak, y);
  }
  CHECK_NEAR(y, 1.5, 1e-3);
  CHECK(peak < 1.6f);
  CHECK(std::fabs(pid.integral()) <= 2.0f);
}

TEST(pid_derivative_on_measurement_has_no_setpoint_kick) {
  Pid pid({0.0f, 0.0f, 1.0f});
  pid.update(0, 0, 0.01f, 0, -100, 100);
  CHECK_NEAR(pid.update(5.0f, 0, 0.01f, 0, -100, 100), 0.0, 1e-9);
  CHECK_NEAR(pid.update(5.0f, 0.01f, 0.01f, 0, -100, 100), -1.0, 1e-4);
}

TEST(calibration_table_interpolates_inverts_and_validates) {
  PiecewiseLinear t;
  t.n = 3;
  t.x[0] = 0; t.x[1] = 0.2f; t.x[2] = 0.6f;
  t.y[0] = 0; t.y[1] = 5.0f; t.y[2] = 13.0f;
  CHECK(t.valid());
  CHECK_NEAR(t.eval(0.1f), 2.5, 1e-6);
  CHECK_NEAR(t.eval(0.4f), 9.0, 1e-5);
  CHECK_NEAR(t.eval(0.8f), 17.0, 1e-5);  // linear beyond the ends
  CHECK_NEAR(t.inverse(9.0f), 0.4, 1e-6);
  t.y[2] = 4.0f;
  CHECK(!t.valid());  // not invertible
  t.y[2] = NAN;
  CHECK(!t.valid());
  t.n = 1;
  CHECK(!t.valid());
}

TEST(fsr_divider_conversion) {
  FsrCircuit c{3.3f, 100000.0f, 3.3f, 12};
  CHECK_NEAR(c.conductance_us(0), 0.0, 1e-9);
  // V = 1.65 V: R_fsr = R_pd, conductance 10 uS.
  CHECK_NEAR(c.conductance_us(uint16_t(std::lround(4095 * 0.5))), 10.0, 0.02);
  CHECK(std::isfinite(c.conductance_us(4095)));
}

TEST(periodic_task_runs_on_schedule_and_counts_overruns) {
  PeriodicTask t(10000);
  t.start(0);
  int runs = 0;
  for (uint64_t now = 0; now <= 100000; now += 1000) runs += t.due(now);
  CHECK(runs == 10);
  CHECK(t.overruns() == 0);
  CHECK(t.due(135000));
  CHECK(t.overruns() == 1);
  CHECK(!t.due(140000));
  CHECK(t.due(145000));
}

RUN_TESTS()
