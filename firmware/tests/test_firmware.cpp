// The firmware core against the plant on a simulated clock: control loops and the supervisor.
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstring>

#include "../emulator/sim_set.hpp"
#include "check.hpp"
#include "sim_rig.hpp"

using namespace exo;
using namespace exo::proto;
using test::Rig;

constexpr int kIndex = 1;

static bool has(const std::vector<std::string>& ev, const char* name) {
  return std::find(ev.begin(), ev.end(), name) != ev.end();
}

TEST(no_motion_after_power_up_until_armed) {
  Rig rig;
  auto c = Rig::command(Mode::POSITION, 0.008f, kIndex);
  rig.send(Hello{kProtocolVersion});
  rig.send(c);
  rig.run(1.0, &c);
  CHECK(!rig.fw.armed());
  CHECK(rig.hal.plant.axis(kIndex).x == 0.0);
  CHECK(!rig.acks.empty() && rig.acks[0].status == uint8_t(AckStatus::NOT_ARMED));
  CHECK(rig.telemetry.back().faults & fault::NOT_ARMED);
}

TEST(reset_flag_until_the_first_hello) {
  Rig rig;
  rig.run(0.2);
  CHECK(rig.telemetry.back().faults & fault::RESET);
  rig.send(Hello{kProtocolVersion});
  rig.run(0.2);
  CHECK(!(rig.telemetry.back().faults & fault::RESET));
}

TEST(arm_needs_a_session_with_the_same_protocol_version) {
  Rig rig;
  rig.send(Hello{uint16_t(kProtocolVersion + 1)});
  rig.send(Arm{});
  rig.run(0.02);
  CHECK(!rig.fw.armed());
}

TEST(position_loop_closes_a_digit) {
  Rig rig;
  rig.open_and_arm();
  CHECK(rig.fw.armed());
  auto c = Rig::command(Mode::POSITION, 0.007f, kIndex);
  rig.send(c);
  rig.run(3.0, &c);
  CHECK_NEAR(rig.fw.axis(kIndex).position, 0.007, 0.0001);
  CHECK_NEAR(rig.hal.plant.axis(kIndex).x, 0.007, 0.0001);
  CHECK(rig.hal.plant.axis(0).x == 0.0);  // others stay OFF
  CHECK(rig.telemetry.back().faults == 0);
}

TEST(force_loop_holds_a_force_within_ten_percent) {
  Rig rig;
  rig.open_and_arm();
  auto c = Rig::command(Mode::FORCE, 5.0f, kIndex);
  rig.send(c);
  rig.run(10.0, &c);
  float worst = 0;
  for (int k = 0; k < 20; ++k) {  // the last two seconds
    rig.run(0.1, &c);
    worst = std::max(worst, std::fabs(rig.fw.axis(kIndex).force - 5.0f));
  }
  CHECK(worst < 0.5f);
  CHECK(rig.fw.axis(kIndex).position > rig.hal.plant.axis(kIndex).contact_at);
  CHECK(rig.telemetry.back().faults == 0);
}

TEST(force_loop_overshoots_a_contact_by_little) {
  // Closing in FORCE onto an object (4 N/mm) at 5 N: the 2 Hz filtered current lags the
  // contact, so the drive that carried the approach would press on; the current cap bounds it.
  Rig rig;
  rig.open_and_arm();
  rig.hal.plant.axis(kIndex).contact_at = 0.004;
  auto c = Rig::command(Mode::FORCE, 5.0f, kIndex);
  rig.send(c);
  double peak = 0;
  for (int k = 0; k < 40; ++k) { rig.run(0.1, &c); peak = std::max(peak, rig.hal.plant.axis(kIndex).load); }
  double gain = rig.hal.plant.axis(kIndex).true_force(0.15) / (kNominalNPerA * 0.15);
  std::printf("  5 N force onto an object: peak %.2f N (true/nominal gain %.3f)\n", peak, gain);
  // The current may exceed the setpoint's by kForceCurrentMargin (10 %), plus 5 % for the
  // filter and the plant; without the cap this contact peaked at 1.23 x.
  CHECK(peak < (1.0 + params::kForceCurrentMargin + 0.05) * 5.0 * gain);
}

TEST(force_loop_yields_when_the_object_pushes_the_digit_open) {
  // A held object that pushes the digit open (here at 4 mm/s, as a heavy object does when the
  // arm lifts): the back-EMF of the opening would drive the current up; FORCE yields instead.
  Rig rig;
  rig.open_and_arm();
  auto& ax = rig.hal.plant.axis(kIndex);
  ax.contact_at = 0.006;
  auto c = Rig::command(Mode::FORCE, 5.0f, kIndex);
  rig.send(c);
  rig.run(3.0, &c);
  // The rotor's inertia (20 kg reflected) resists the first tenths of a second of any
  // push; what the yield bounds is the force while the push goes on.
  double sum = 0;
  int n = 0;
  for (int k = 0; k < 100; ++k) {
    ax.contact_at -= 0.00004;  // 4 mm/s toward open
    rig.run(0.01, &c);
    if (k >= 50) { sum += ax.load; ++n; }
  }
  double gain = ax.true_force(0.15) / (kNominalNPerA * 0.15);
  std::printf("  5 N held while pushed open: %.2f N on the object (true/nominal gain %.3f)\n",
              sum / n, gain);
  // Within the current margin, plus 10 % for the rotor's inertia and the filter's lag.
  CHECK(sum / n < (1.0 + params::kForceCurrentMargin + 0.1) * 5.0 * gain);
  CHECK(rig.fw.faults() == 0);
}

// The spring plant's drive (AxisPlant::step, the calibration bench's): 12 N of finger on a nut
// whose motor pushes a third of that. Back-drivable, the finger drives the nut back; a
// self-locking screw (the real gear's) holds it where it stands, and the motor's current is a
// locked rotor's at that duty. Opening, the same finger pushes the nut along: the back-drivable
// nut runs ahead of its motor, the self-locking one no faster than the motor turns free.
TEST(a_self_locking_spring_plant_holds_what_its_motor_cannot_and_opens_at_the_motors_speed) {
  for (bool locking : {false, true}) {
    emu::AxisPlant ax = emu::Plant(emu::PlantConfig{}).axis(kIndex);
    ax.self_locking = locking;
    ax.contact_at = 0.005;
    ax.x = 0.008;  // 3 mm into a 4 N/mm finger: 12 N
    double press = 0.0;
    for (double d = 0.0; ax.stall_force(d) < 4.0; d += 0.001) press = d;
    for (int k = 0; k < 2000; ++k) ax.step(press, true, 1e-4);  // 0.2 s
    const double back_mm = (0.008 - ax.x) * 1e3;
    std::printf("  %s: the nut moved back %.3f mm under 12 N, pressing %.2f N\n",
                locking ? "self-locking" : "back-drivable", back_mm, ax.stall_force(press));
    if (locking) {
      CHECK(std::fabs(back_mm) < 1e-9);
      CHECK_NEAR(ax.amps, press * ax.i_stall, 1e-9);
    } else {
      CHECK(back_mm > 0.5);
    }
    ax.x = 0.008;
    ax.v = 0.0;
    const double open = -0.02;  // free speed 0.4 mm/s toward open
    double fastest = 0.0;
    for (int k = 0; k < 5000; ++k) {
      ax.step(open, true, 1e-4);
      fastest = std::fmin(fastest, ax.v);
    }
    std::printf("  %s: opening at most %.2f mm/s (the motor's free speed %.2f)\n",
                locking ? "self-locking" : "back-drivable", -fastest * 1e3,
                -ax.free_speed(open) * 1e3);
    if (locking) CHECK(fastest >= ax.free_speed(open) - 1e-12);
    else CHECK(fastest < 2.0 * ax.free_speed(open));
  }
}

// Armed, the index moved to 8 mm in POSITION and held there; returns the command to keep
// sending.
static Command close_the_index_to_8_mm(Rig& rig) {
  rig.open_and_arm();
  auto c = Rig::command(Mode::POSITION, 0.008f, kIndex);
  rig.send(c);
  rig.run(2.5, &c);
  return c;
}

TEST(watchdog_releases_within_300_ms_at_the_safe_speed) {
  Rig rig;
  auto c = close_the_index_to_8_mm(rig);
  float closed = rig.fw.axis(kIndex).position;
  uint64_t last = rig.hal.t_us;
  rig.send(Heartbeat{});
  rig.run(0.29);
  CHECK(rig.fw.armed());
  rig.run(0.02);  // 300 ms plus one control tick
  CHECK(!rig.fw.armed());
  CHECK(has(rig.hal.events, "watchdog"));
  CHECK(rig.fw.axis(kIndex).mode == Mode::RELEASE);
  CHECK(rig.fw.faults() & fault::HEARTBEAT_TIMEOUT);
  (void)last;
  // Opens at 5 mm/s: 8 mm takes 1.6 s; a command now is refused (not armed).
  rig.send(c);
  rig.run(0.8);
  float mid = rig.fw.axis(kIndex).position;
  CHECK_NEAR(closed - mid, 0.8 * params::kLinearReleaseSpeedMps, 0.0012);
  rig.run(2.0);
  CHECK(rig.fw.axis(kIndex).mode == Mode::OFF);
  CHECK(rig.fw.axis(kIndex).position < 0.0005f);
}

TEST(force_setpoints_are_clamped_to_the_limit) {
  Rig rig;
  rig.open_and_arm();
  auto c = Rig::command(Mode::FORCE, 40.0f, kIndex);
  rig.send(c);
  rig.run(0.05);
  CHECK(!rig.acks.empty() && rig.acks.back().status == uint8_t(AckStatus::CLAMPED));
  CHECK(rig.fw.axis(kIndex).setpoint == params::kLinearForceMaxN);
}

// A motor twice as strong as the nominal model, held by a rigid object, commanded FORCE at
// the limit: the duty cap (the nominal stall duty of the limit) lets twice the current
// through. Returns the command, to keep sending.
static Command press_a_strong_motor_on_a_rigid_object(Rig& rig) {
  rig.hal.plant.axis(kIndex).i_stall = 2 * kMotorStallCurrentA;
  rig.hal.plant.axis(kIndex).contact_k = 40000.0;
  auto c = Rig::command(Mode::FORCE, params::kLinearForceMaxN, kIndex);
  rig.send(c);
  return c;
}

TEST(measured_over_force_latches_and_releases) {
  Rig rig;
  rig.open_and_arm();
  auto c = press_a_strong_motor_on_a_rigid_object(rig);
  rig.run(4.0, &c);
  CHECK(has(rig.hal.events, "over_force"));
  CHECK(rig.fw.faults() & fault::OVER_FORCE);
  CHECK(rig.fw.axis(kIndex).mode == Mode::RELEASE || rig.fw.axis(kIndex).mode == Mode::OFF);
}

TEST(stall_is_detected_when_a_release_cannot_move) {
  Rig rig;
  rig.open_and_arm();
  auto c = Rig::command(Mode::POSITION, 0.006f, kIndex);
  rig.send(c);
  rig.run(2.0, &c);
  rig.hal.plant.axis(kIndex).jammed = true;  // the lead screw seizes
  auto r = Rig::command(Mode::RELEASE, 0.0f, kIndex);
  rig.send(r);
  rig.run(2.5);
  CHECK(has(rig.hal.events, "stall"));
  CHECK(rig.fw.faults() & fault::STALL);
  // It stopped driving the seized motor.
  CHECK(std::fabs(rig.hal.plant.axis(kIndex).amps) < 0.2 * kMotorStallCurrentA);
}

TEST(a_position_move_blocked_by_an_object_rests_on_it_gently) {
  Rig rig;
  rig.open_and_arm();
  rig.hal.plant.axis(kIndex).contact_at = 0.005;  // an object (4 N/mm) in the digit's way
  auto c = Rig::command(Mode::POSITION, params::kPositionMax[kIndex], kIndex);
  rig.send(c);
  double peak = 0;
  for (int k = 0; k < 50; ++k) { rig.run(0.1, &c); peak = std::max(peak, rig.hal.plant.axis(kIndex).load); }
  double rest = rig.hal.plant.axis(kIndex).load;
  std::printf("  blocked position move: peak %.2f N, resting %.2f N\n", peak, rest);
  // It rests at about kPositionForceShare x the limit (within half of it either way: the
  // motor's true gain differs from the nominal one), never near the limit, and holds five
  // seconds without a fault.
  const double limit_n = params::kPositionForceShare * params::kLinearForceMaxN;
  CHECK(rest > 0.5 * limit_n && rest < 1.5 * limit_n);
  CHECK(peak < 0.8 * params::kLinearForceMaxN);
  CHECK(rig.fw.faults() == 0);
  CHECK(!has(rig.hal.events, "stall"));
}

TEST(a_free_position_move_keeps_full_speed) {
  Rig rig;
  rig.open_and_arm();
  rig.hal.plant.set_object_in_way(kIndex, false);
  auto c = Rig::command(Mode::POSITION, params::kPositionMax[kIndex], kIndex);
  rig.send(c);
  rig.run(0.4, &c);
  std::printf("  free position move: %.1f mm/s after 0.4 s\n", rig.fw.axis(kIndex).speed * 1e3);
  // The limit is on the winding current, not the duty: unloaded, the nut runs as fast as the
  // supervisor's duty cap (the stall duty of the force limit, about 0.52) allows, about half
  // its no-load speed, as before POSITION had a current limit.
  CHECK(rig.fw.axis(kIndex).speed > 0.45 * params::kLinearSpeedMaxMps);
}

TEST(current_sense_at_full_scale_flags_sensor_range_and_releases) {
  Rig rig;
  rig.open_and_arm();
  rig.hal.plant.axis(kIndex).sense_stuck_high = true;
  auto c = Rig::command(Mode::POSITION, 0.006f, kIndex);
  rig.send(c);
  rig.run(1.0, &c);
  CHECK(has(rig.hal.events, "sensor_range"));
  CHECK(rig.fw.faults() & fault::SENSOR_RANGE);
  CHECK(rig.fw.axis(kIndex).mode == Mode::RELEASE || rig.fw.axis(kIndex).mode == Mode::OFF);
}

TEST(duty_cap_bounds_the_force_even_when_current_reads_low) {
  Rig rig;
  rig.open_and_arm();
  // The most under-reading table the firmware takes (a quarter under nominal), on this
  // rig's motor, 9.5 % stronger than nominal: the current loop pushes harder than asked,
  // and the duty cap still bounds it (19.6 N for the 13 N limit; 25 N is the motor's stall).
  CalTable t;
  t.target = kIndex; t.n_points = 2; t.x[1] = 1.0f; t.y[1] = 0.75f * kNominalNPerA;
  rig.send(t);
  rig.run(0.01);
  CHECK(!rig.acks.empty() && rig.acks.back().status == uint8_t(AckStatus::OK));
  auto c = Rig::command(Mode::FORCE, 13.0f, kIndex);
  rig.send(c);
  double peak = 0;
  for (int k = 0; k < 60; ++k) { rig.run(0.1, &c); peak = std::max(peak, rig.hal.plant.axis(kIndex).load); }
  std::printf("  most under-reading table taken: peak %.2f N for the 13 N limit\n", peak);
  CHECK(peak < 1.6 * params::kLinearForceMaxN);
}

// A table far from the motor would switch off the duty cap and the over-force trip (a 5 N
// FORCE command pressed 25.8 N through a table in mA, with no fault): it is refused, and
// the table in use stays.
TEST(an_actuator_table_far_from_the_motor_is_refused) {
  Rig rig;
  rig.open_and_arm();
  auto table = [](std::initializer_list<float> x, std::initializer_list<float> y) {
    CalTable t;
    t.target = kIndex; t.n_points = uint8_t(x.size());
    std::copy(x.begin(), x.end(), t.x); std::copy(y.begin(), y.end(), t.y);
    return t;
  };
  const CalTable bad[] = {
      table({0.0f, 750.0f}, {0.0f, 25.0f}),                  // current in mA
      table({0.0f, 1000.0f}, {0.0f, 4.0f}),                  // an FSR table (uS -> N)
      table({0.0f, 1.0f}, {0.0f, kNominalNPerA / 8}),        // under-reads eight-fold
      table({0.0f, 0.3f, 1.0f}, {0.0f, 10.0f, 10.5f}),       // one flat segment
      table({-3e38f, 3e38f}, {-3e38f, 3e38f}),               // overflows to NaN inside
      table({0.0f, 1.0f}, {5.0f, 5.0f + kNominalNPerA}),     // reads 5 N at no current
  };
  for (const CalTable& t : bad) {
    rig.send(t);
    rig.run(0.01);
    CHECK(!rig.acks.empty() && rig.acks.back().status == uint8_t(AckStatus::BAD_VALUE));
  }
  CHECK_NEAR(rig.fw.table(kIndex).eval(0.75f), 25.0f, 1e-3);
  // A fitted table of a real motor (8 % strong, curving up, friction offset) is taken.
  rig.send(table({0.0f, 0.47f, 0.94f}, {-0.6f, 16.5f, 36.0f}));
  rig.run(0.01);
  CHECK(rig.acks.back().status == uint8_t(AckStatus::OK));
}

TEST(stop_releases_and_disarms) {
  Rig rig;
  rig.open_and_arm();
  auto c = Rig::command(Mode::POSITION, 0.006f, kIndex);
  rig.send(c);
  rig.run(2.0, &c);
  rig.send(Stop{});
  rig.run(0.05);
  CHECK(!rig.fw.armed());
  CHECK(rig.fw.axis(kIndex).mode == Mode::RELEASE);
  rig.run(2.0);
  CHECK(rig.fw.axis(kIndex).mode == Mode::OFF);
}

// The index released all the way: OFF, at its open end, pressing nothing.
static void check_opened(Rig& rig) {
  CHECK(rig.fw.axis(kIndex).mode == Mode::OFF);
  CHECK(rig.fw.axis(kIndex).position < 0.0005f);
  CHECK(rig.hal.plant.axis(kIndex).load < 0.01);
}

// The gear does not back-drive: an axis left OFF where it pressed keeps pressing, so STOP
// (and the watchdog) must open it too. It used to release only the axes still driven.
TEST(stop_opens_a_digit_left_off_while_it_pressed) {
  Rig rig;
  rig.open_and_arm();
  auto c = Rig::command(Mode::FORCE, 8.0f, kIndex);
  rig.send(c);
  rig.run(6.0, &c);
  auto off = Rig::command(Mode::OFF, 0.0f);
  rig.send(off);
  rig.run(0.5, &off);
  CHECK(rig.fw.axis(kIndex).mode == Mode::OFF);
  CHECK(rig.hal.plant.axis(kIndex).load > 5.0);  // still pressing, unpowered
  rig.send(Stop{});
  rig.run(0.05);
  CHECK(rig.fw.axis(kIndex).mode == Mode::RELEASE);
  rig.run(4.0);
  check_opened(rig);
}

// A faulted axis only opens: an OFF command in the middle of its release (a host holding
// the other axes OFF) used to stop the release where it was and leave the digit pressing.
TEST(an_off_command_does_not_cut_a_faulted_axis_release_short) {
  Rig rig;
  rig.open_and_arm();
  auto c = press_a_strong_motor_on_a_rigid_object(rig);
  for (int k = 0; k < 400 && !(rig.fw.faults() & fault::OVER_FORCE); ++k) rig.run(0.01, &c);
  CHECK(rig.fw.faults() & fault::OVER_FORCE);
  CHECK(rig.fw.axis(kIndex).mode == Mode::RELEASE);
  auto off = Rig::command(Mode::OFF, 0.0f);
  rig.send(off);
  rig.run(0.01);
  CHECK(rig.fw.axis(kIndex).mode == Mode::RELEASE);
  rig.run(3.0, &off);
  check_opened(rig);
}

// ... but a release that stalled (a seized screw) is not driven again by every command.
TEST(a_stalled_release_is_not_restarted_by_commands_or_stop) {
  Rig rig;
  rig.open_and_arm();
  auto c = Rig::command(Mode::POSITION, 0.006f, kIndex);
  rig.send(c);
  rig.run(2.0, &c);
  rig.hal.plant.axis(kIndex).jammed = true;
  auto r = Rig::command(Mode::RELEASE, 0.0f, kIndex);
  rig.send(r);
  rig.run(2.5);
  CHECK(rig.fw.faults() & fault::STALL);
  CHECK(rig.fw.axis(kIndex).mode == Mode::OFF);
  auto off = Rig::command(Mode::OFF, 0.0f);
  rig.send(off);
  rig.run(1.0, &off);
  rig.send(Stop{});
  rig.run(1.0);
  CHECK(rig.fw.axis(kIndex).mode == Mode::OFF);
  CHECK(std::fabs(rig.hal.plant.axis(kIndex).amps) < 0.01 * kMotorStallCurrentA);
}

TEST(hello_on_reconnect_disarms) {
  Rig rig;
  rig.open_and_arm();
  rig.send(Hello{kProtocolVersion});
  rig.run(0.02);
  CHECK(!rig.fw.armed());
}

TEST(replayed_and_corrupted_commands_are_counted_never_acted_on) {
  Rig rig;
  rig.open_and_arm();
  auto close = Rig::command(Mode::POSITION, 0.004f, kIndex);
  auto far = Rig::command(Mode::POSITION, 0.012f, kIndex);
  rig.send(close, 100);
  rig.send(far, 99);   // replay of an older frame
  rig.send(far, 100);  // same seq again
  uint8_t buf[kMaxWireBytes];
  size_t n = build_frame(far, 101, buf, sizeof(buf));
  buf[n / 2] ^= 0x40;
  if (buf[n / 2] == 0) buf[n / 2] = 0x40;
  rig.fw.on_rx(buf, n);  // corrupted
  rig.fw.on_rx(buf, n / 2);  // truncated (completed by the next delimiter)
  uint8_t zero = 0;
  rig.fw.on_rx(&zero, 1);
  CHECK(rig.fw.axis(kIndex).setpoint == 0.004f);
  CHECK(rig.fw.link_stats().drop_replayed == 2);
  CHECK(rig.fw.link_stats().drop_crc + rig.fw.link_stats().drop_malformed == 2);
  rig.seq = 102;
  rig.run(0.2);
  CHECK(rig.telemetry.back().drop_replayed == 2);
}

TEST(calibration_table_round_trip_and_fsr_sample) {
  Rig rig;
  rig.open_and_arm();
  CalTable t;
  t.target = 6; t.n_points = 3;
  t.x[0] = 0; t.x[1] = 100; t.x[2] = 400; t.y[0] = 0; t.y[1] = 1.2f; t.y[2] = 4.5f;
  rig.send(t);
  rig.run(0.05);
  CHECK(rig.acks.back().status == uint8_t(AckStatus::OK));
  CHECK(rig.fw.table(6).n == 3 && rig.fw.table(6).y[2] == 4.5f);
  CalTable bad = t;
  bad.y[2] = 0.5f;  // not increasing
  rig.send(bad);
  rig.run(0.05);
  CHECK(rig.acks.back().status == uint8_t(AckStatus::BAD_VALUE));
  rig.hal.plant.set_weight_g(0, 100.0);
  rig.run(0.2);
  CHECK(rig.fw.fsr_force_n(0) > 0.3f);
}

TEST(replayed_hello_is_dropped_counted_and_never_acted_on) {
  Rig rig;
  rig.open_and_arm();  // HELLO seq 0, ARM seq 1
  auto c = Rig::command(Mode::POSITION, 0.004f, kIndex);
  rig.send(c);
  rig.run(0.05);
  size_t replies = rig.hello_replies.size();
  Hello h;
  h.protocol_version = kProtocolVersion;
  rig.send(h, 0);  // the session's own HELLO again
  rig.send(h, 1);  // an already used seq
  rig.run(0.05, &c);
  CHECK(rig.fw.armed());
  CHECK(rig.fw.axis(kIndex).mode == Mode::POSITION);
  CHECK(rig.hello_replies.size() == replies);  // not answered
  CHECK(rig.fw.link_stats().drop_replayed == 2);
  CHECK(rig.telemetry.back().drop_replayed == 2);
}

TEST(replay_window_edges_are_32767_fresh_and_32768_a_replay) {
  Rig rig;
  rig.send(Heartbeat{}, 100);
  rig.send(Heartbeat{}, 100 + 32767);  // newest by 32767: fresh
  CHECK(rig.fw.link_stats().rx_frames == 2 && rig.fw.link_stats().drop_replayed == 0);
  rig.send(Heartbeat{}, uint16_t(100 + 32767 + 32768));  // 32768 ahead: a replay
  CHECK(rig.fw.link_stats().drop_replayed == 1);
  rig.send(Heartbeat{}, 100 + 32767);  // the same seq again: a replay
  CHECK(rig.fw.link_stats().drop_replayed == 2);
}

TEST(a_new_host_starts_above_last_rx_seq) {
  Rig rig;
  rig.open_and_arm();
  rig.send(Stop{}, 500);
  rig.run(0.15);
  CHECK(rig.telemetry.back().last_rx_seq == 500);
  // A second host numbering from 0 is a replay; from last_rx_seq + 1 it opens a session.
  Hello h;
  h.protocol_version = kProtocolVersion;
  size_t replies = rig.hello_replies.size();
  rig.send(h, 0);
  rig.run(0.02);
  CHECK(rig.hello_replies.size() == replies);
  rig.send(h, rig.telemetry.back().last_rx_seq + 1);
  rig.send(Arm{}, 502);
  rig.run(0.02);
  CHECK(rig.hello_replies.size() == replies + 1);
  CHECK(rig.fw.armed());
}

TEST(hello_of_another_protocol_version_is_refused_explicitly) {
  Rig rig;
  rig.open_and_arm();
  Hello h;
  h.protocol_version = uint16_t(kProtocolVersion + 1);
  rig.send(h);
  rig.run(0.02);
  CHECK(!rig.fw.armed());  // a new host: the session ends either way
  CHECK(!rig.acks.empty());
  CHECK(rig.acks.back().acked_type == uint8_t(MsgType::HELLO));
  CHECK(rig.acks.back().status == uint8_t(AckStatus::BAD_VERSION));
  CHECK(!rig.hello_replies.empty() && rig.hello_replies.back().protocol_version == kProtocolVersion);
  rig.send(Arm{});
  rig.run(0.02);
  CHECK(rig.acks.back().acked_type == uint8_t(MsgType::ARM));
  CHECK(rig.acks.back().status == uint8_t(AckStatus::BAD_STATE));
  CHECK(!rig.fw.armed());
}

TEST(empty_and_short_frames_count_as_malformed) {
  Rig rig;
  const uint8_t empties[] = {0x00, 0x00};  // two empty frames
  rig.fw.on_rx(empties, sizeof(empties));
  CHECK(rig.fw.link_stats().drop_malformed == 2);
  const uint8_t empty_cobs[] = {0x01, 0x00};  // COBS of nothing: zero bytes, shorter than 5
  rig.fw.on_rx(empty_cobs, sizeof(empty_cobs));
  const uint8_t bad_cobs[] = {0x05, 0x01, 0x00};  // a code byte running past the block
  rig.fw.on_rx(bad_cobs, sizeof(bad_cobs));
  CHECK(rig.fw.link_stats().drop_malformed == 4);
  rig.run(0.15);
  CHECK(rig.telemetry.back().drop_malformed == 4);
}

TEST(fsr_targets_are_6_and_7_in_every_message) {
  Rig rig;
  rig.open_and_arm();
  rig.hal.plant.set_weight_g(1, 100.0);
  rig.run(0.2);
  CalRequest r;
  r.kind = uint8_t(CalKind::FSR_SAMPLE);
  size_t acks = rig.acks.size();
  for (uint8_t target : {uint8_t(0), uint8_t(1), uint8_t(5), uint8_t(8)}) {
    r.target = target;
    rig.send(r);
  }
  rig.run(0.02);
  CHECK(rig.acks.size() == acks + 4);
  for (size_t k = acks; k < rig.acks.size(); ++k) CHECK(rig.acks[k].status == uint8_t(AckStatus::BAD_VALUE));
  r.target = 7;  // FSR 1 (index fingertip)
  rig.send(r);
  rig.run(0.02);
  CHECK(!rig.cal_data.empty() && rig.cal_data.back().target == 7 && rig.cal_data.back().count == 3);
  CHECK(rig.cal_data.back().values[2] > 0.3f);  // the 100 g (0.98 N) on FSR 1
  r.kind = uint8_t(CalKind::TABLE_READ);
  rig.send(r);  // table 7 is FSR 1's, as CAL_TABLE numbers it
  rig.run(0.02);
  CHECK(rig.cal_data.back().kind == uint8_t(CalKind::TABLE_READ) && rig.cal_data.back().target == 7);
}

TEST(sim_set_is_unsupported_on_a_board_and_bad_values_are_bad_value_in_the_emulator) {
  Rig rig;  // RigHal: a board without simulation
  SimSet s;
  s.kind = uint8_t(SimKind::FSR_WEIGHT_G); s.target = 6; s.value = 100;
  rig.send(s);
  rig.run(0.02);
  CHECK(rig.acks.back().acked_type == uint8_t(MsgType::SIM_SET));
  CHECK(rig.acks.back().status == uint8_t(AckStatus::UNSUPPORTED));
  using emu::check_sim_set;
  auto kind = [](SimKind k) { return uint8_t(k); };
  CHECK(check_sim_set(kind(SimKind::FSR_WEIGHT_G), 6, 100) == SimResult::OK);
  CHECK(check_sim_set(kind(SimKind::FSR_WEIGHT_G), 7, 0) == SimResult::OK);
  CHECK(check_sim_set(kind(SimKind::FSR_WEIGHT_G), 0, 100) == SimResult::BAD_VALUE);
  CHECK(check_sim_set(kind(SimKind::FSR_WEIGHT_G), 1, 100) == SimResult::BAD_VALUE);
  CHECK(check_sim_set(kind(SimKind::FSR_WEIGHT_G), 6, -1) == SimResult::BAD_VALUE);
  CHECK(check_sim_set(kind(SimKind::JAM), 5, 1) == SimResult::OK);
  CHECK(check_sim_set(kind(SimKind::JAM), 6, 1) == SimResult::BAD_VALUE);
  CHECK(check_sim_set(kind(SimKind::JAM), 1, 0.5f) == SimResult::BAD_VALUE);
  CHECK(check_sim_set(kind(SimKind::SENSOR_PIN), 7, 1) == SimResult::OK);
  CHECK(check_sim_set(kind(SimKind::SENSOR_PIN), 8, 1) == SimResult::BAD_VALUE);
  CHECK(check_sim_set(kind(SimKind::TELEMETRY_STALL_S), 0, 61) == SimResult::BAD_VALUE);
  CHECK(check_sim_set(kind(SimKind::UNPLUG_S), 0, 0) == SimResult::BAD_VALUE);
  CHECK(check_sim_set(99, 0, 0) == SimResult::BAD_VALUE);
}

TEST(force_setpoints_clamp_at_both_ends) {
  Rig rig;
  rig.open_and_arm();
  auto c = Rig::command(Mode::FORCE, -1.0f, kIndex);
  rig.send(c);
  rig.run(0.02);
  CHECK(rig.acks.back().status == uint8_t(AckStatus::CLAMPED));
  CHECK(rig.fw.axis(kIndex).setpoint == 0.0f);
  auto p = Rig::command(Mode::POSITION, -0.01f, kIndex);
  rig.send(p);
  rig.run(0.02);
  CHECK(rig.acks.back().status == uint8_t(AckStatus::CLAMPED));
  CHECK(rig.fw.axis(kIndex).setpoint == params::kPositionMin[kIndex]);
}

RUN_TESTS()

// The board's encoders count from power-up: after a reset with the index closed on a finger,
// the core reads it as open. Until it has homed (opened to the end stop) it refuses to press
// and only opens; the host's release homes it. Before homing, the finger stayed held (a
// review's probe: 6.6 N, OVER_POSITION latched, ARM refused).
static void close_the_index_on_a_finger_before_power_up(Rig& rig) {
  emu::AxisPlant& ax = rig.hal.plant.axis(kIndex);
  ax.contact_at = 0.005;
  ax.x = 0.008;  // 3 mm into a 4 N/mm finger: 12 N, held by the gear
  rig.hal.power_up();
}

// Homed: eased off the end stop, then opened free of it: OFF, open, pressing nothing.
static void check_homed_open(Rig& rig) {
  const emu::AxisPlant& ax = rig.hal.plant.axis(kIndex);
  CHECK(rig.fw.axis(kIndex).mode == Mode::OFF);
  CHECK(has(rig.hal.events, "homed") && has(rig.hal.events, "eased"));
  CHECK(rig.fw.axis(kIndex).position >= 0.0f);
  CHECK(rig.fw.axis(kIndex).position <= rig.fw.safety.release_done_m);  // open
  CHECK(!rig.fw.axis(kIndex).rests_open);
  CHECK(ax.x < 0.0005);
  CHECK(ax.load < 0.01);
  CHECK(ax.open_push < 0.01);  // nor its end stop
}

TEST(after_a_reset_with_a_digit_closed_the_release_homes_it_open) {
  Rig rig(true);
  close_the_index_on_a_finger_before_power_up(rig);
  rig.open_and_arm();
  CHECK(rig.fw.armed());
  CHECK_NEAR(rig.fw.axis(kIndex).position, 0.0, 1e-6);  // reads as open: it is not
  auto press = Rig::command(Mode::FORCE, 3.0f, kIndex);
  rig.send(press);
  rig.run(0.05, &press);
  CHECK(!rig.acks.empty() && rig.acks.back().status == uint8_t(AckStatus::BAD_STATE));
  CHECK(rig.fw.axis(kIndex).mode == Mode::RELEASE);
  auto release = Rig::command(Mode::RELEASE, 0.0f);
  rig.send(release);
  rig.run(4.0, &release);
  CHECK(has(rig.hal.events, "homed"));
  for (int i = 0; i < kNAxes; ++i) CHECK(rig.fw.axis(i).mode == Mode::OFF);
  check_homed_open(rig);
  CHECK_NEAR(rig.fw.axis(kIndex).position, rig.hal.plant.axis(kIndex).x, 0.0005);
  CHECK(rig.fw.faults() == 0);
  // Homed, it runs: a position move lands where the plant is.
  auto move = Rig::command(Mode::POSITION, 0.004f, kIndex);
  rig.send(move);
  rig.run(2.0, &move);
  CHECK(rig.acks.back().status == uint8_t(AckStatus::BAD_STATE));  // only the refused one
  CHECK_NEAR(rig.hal.plant.axis(kIndex).x, 0.004, 0.0005);
}

TEST(a_stop_after_a_reset_opens_a_closed_digit_without_arming) {
  Rig rig(true);
  close_the_index_on_a_finger_before_power_up(rig);
  rig.send(Hello{kProtocolVersion});
  rig.send(Stop{});
  rig.run(4.0);
  CHECK(!rig.fw.armed());
  CHECK(has(rig.hal.events, "homed"));
  CHECK(rig.fw.axis(kIndex).mode == Mode::OFF);
  CHECK(rig.hal.plant.axis(kIndex).load < 0.01);
}

TEST(a_homing_that_finds_no_end_stop_faults_stall_and_stays_unhomed) {
  Rig rig(true);
  rig.hal.plant.axis(kIndex).stop_k = 0;  // nothing stops it opening (a broken end stop)
  rig.hal.power_up();
  rig.open_and_arm();
  auto release = Rig::command(Mode::RELEASE, 0.0f);
  rig.send(release);
  rig.run(6.0, &release);
  CHECK(has(rig.hal.events, "home_failed"));
  CHECK(rig.fw.axis(kIndex).mode == Mode::OFF);
  CHECK(rig.fw.faults() & fault::STALL);
  auto press = Rig::command(Mode::FORCE, 3.0f, kIndex);
  rig.send(press);
  rig.run(0.05, &press);
  CHECK(rig.acks.back().status == uint8_t(AckStatus::BAD_STATE));
  CHECK(rig.fw.axis(kIndex).mode != Mode::FORCE);
}

// A table is refused under a running controller, taken while an actuator releases (homing
// after a reset included): a host reconnecting then sends its calibration at once.
TEST(an_actuator_table_waits_for_no_controller_but_not_for_a_release) {
  Rig rig(true);
  close_the_index_on_a_finger_before_power_up(rig);
  rig.send(Hello{kProtocolVersion});
  rig.send(Stop{});
  rig.run(0.1);
  CHECK(rig.fw.axis(kIndex).mode == Mode::RELEASE);
  CalTable t;
  t.target = kIndex; t.n_points = 2;
  t.x[0] = 0; t.x[1] = 0.5f; t.y[0] = 0; t.y[1] = 0.5f * kNominalNPerA * 1.1f;
  rig.send(t);
  rig.run(0.05);
  CHECK(rig.acks.back().status == uint8_t(AckStatus::OK));
  rig.run(4.0);
  CHECK(rig.fw.axis(kIndex).mode == Mode::OFF);
  rig.send(Arm{});
  auto press = Rig::command(Mode::FORCE, 3.0f, kIndex);
  rig.send(press);
  rig.run(0.2, &press);
  CHECK(rig.fw.axis(kIndex).mode == Mode::FORCE);
  rig.send(t);
  rig.run(0.05, &press);
  CHECK(rig.acks.back().status == uint8_t(AckStatus::BAD_STATE));
}

// A drive without power does not move either: with the motor supply off (a brown-out's
// rail still coming back), the closed index was declared homed where it was, and the gear
// held the finger as before homing existed (a review's probe: 12 N held, then OVER_POSITION
// and ARM refused). A homing needs the winding's current, so it fails instead; with the
// supply back, the next release homes the digit open.
TEST(a_homing_without_motor_power_fails_and_the_next_one_opens_the_digit) {
  Rig rig(true);
  close_the_index_on_a_finger_before_power_up(rig);
  rig.hal.motor_supply = false;
  rig.send(Hello{kProtocolVersion});
  rig.send(Stop{});
  rig.run(7.0);
  CHECK(!has(rig.hal.events, "homed"));
  CHECK(has(rig.hal.events, "home_failed"));
  CHECK(rig.fw.faults() & fault::STALL);
  rig.hal.motor_supply = true;
  rig.send(Arm{});
  auto release = Rig::command(Mode::RELEASE, 0.0f);
  rig.send(release);
  rig.run(4.0, &release);
  CHECK(has(rig.hal.events, "homed"));
  check_homed_open(rig);
}

// ARM cleared every axis' stall timer, so ARMs closer than the homing's 0.3 s kept it
// pressing the end stop until it timed out (a review's probe).
TEST(repeated_arms_do_not_keep_a_homing_from_ending) {
  Rig rig(true);
  rig.hal.power_up();
  rig.open_and_arm();
  auto release = Rig::command(Mode::RELEASE, 0.0f);
  rig.send(release);
  for (int k = 0; k < 20; ++k) {
    rig.send(Arm{});
    rig.run(0.1, &release);
  }
  for (int i = 0; i < kNAxes; ++i) CHECK(rig.fw.axis(i).mode == Mode::OFF);
  CHECK(!has(rig.hal.events, "home_failed"));
  CHECK(rig.fw.faults() == 0);
}

// A STOP whose release meets a stop at `open_at` (stiffness `stop_k`) on `axis`, run for
// `seconds`: the peak push on that stop, and where the axis was when its ease began.
struct BlockedRelease { double peak = 0, stalled_at = 0; };
static BlockedRelease release_against(Rig& rig, int axis, double open_at, double stop_k,
                                      double seconds) {
  emu::AxisPlant& ax = rig.hal.plant.axis(axis);
  ax.open_at = open_at;
  ax.stop_k = stop_k;
  rig.send(Stop{});
  BlockedRelease r;
  for (int k = 0; k < int(seconds / 0.01); ++k) {
    rig.run(0.01);
    r.peak = std::max(r.peak, ax.open_push);
    if (r.stalled_at == 0 && rig.fw.axis(axis).easing) r.stalled_at = ax.x;
  }
  return r;
}

// A finger that will not extend (a contracture, here stiff: 20 N/mm from 3 mm of stroke):
// a release pushed it open with the motor's whole stall force (peak 28.9 N on the nut). It
// opens with at most release_duty now, and the blocked release ends on STALL; then it eases
// back off the finger, which the gear (it does not back-drive) had kept pushed at 11.1 N.
TEST(a_release_pushes_a_finger_that_will_not_extend_with_at_most_its_duty_then_eases_off) {
  Rig rig;
  close_the_index_to_8_mm(rig);
  emu::AxisPlant& ax = rig.hal.plant.axis(kIndex);
  auto [peak, stalled_at] = release_against(rig, kIndex, 0.003, 20000.0, 4.0);
  double stall_force =
      ax.true_force(rig.fw.safety.release_duty * params::kSupplyV / kMotorResistanceOhm);
  std::printf("  finger that will not extend: peak push %.2f N (stall force at the release duty"
              " %.2f N), %.2f N once eased %.2f mm back\n", peak, stall_force, ax.open_push,
              (ax.x - stalled_at) * 1e3);
  double whole = ax.true_force(params::kSupplyV / kMotorResistanceOhm);  // the motor's stall
  CHECK(peak > 0.5 * stall_force);  // it did push
  CHECK(peak < 1.1 * stall_force);
  CHECK(peak < 0.5 * whole);
  CHECK(rig.fw.faults() & fault::STALL);
  CHECK(has(rig.hal.events, "eased"));
  CHECK(rig.fw.axis(kIndex).mode == Mode::OFF);
  CHECK(ax.open_push < 0.1 * peak);              // the finger is no longer pushed
  CHECK(stalled_at > 0 && ax.x > stalled_at);    // by backing off, towards closing ...
  CHECK(ax.x - stalled_at <= rig.fw.safety.ease_m + 0.0002);   // ... by no more than the ease
  double held = ax.x;
  rig.run(2.0);
  CHECK(ax.x == held);                           // and nothing drives it after that
}

// The thumb CMC eases too: its release blocked at 0.3 rad (a stiff thumb, 20 N*m/rad),
// it backs off that push rather than holding it.
TEST(a_blocked_thumb_rotation_release_eases_off_too) {
  Rig rig;
  rig.open_and_arm();
  auto c = Rig::command(Mode::POSITION, 0.6f, kCmcAxis);
  rig.send(c);
  rig.run(5.0, &c);
  emu::AxisPlant& ax = rig.hal.plant.axis(kCmcAxis);
  CHECK(ax.x > 0.5);
  auto [peak, stalled_at] = release_against(rig, kCmcAxis, 0.3, 20.0, 6.0);
  std::printf("  thumb rotation that will not open: peak push %.3f N*m, %.3f N*m once eased "
              "%.3f rad back\n", peak, ax.open_push, ax.x - stalled_at);
  CHECK(peak > 0.05);
  CHECK(rig.fw.faults() & fault::STALL);
  CHECK(has(rig.hal.events, "eased"));
  CHECK(rig.fw.axis(kCmcAxis).mode == Mode::OFF);
  CHECK(ax.open_push < 0.1 * peak);
  CHECK(stalled_at > 0 && ax.x > stalled_at);
  CHECK(ax.x - stalled_at <= rig.fw.safety.ease_rad + 0.01);
}

// The index booted at 8 mm into a finger that will not extend past 3 mm of stroke (20 N/mm).
static emu::AxisPlant& boot_the_index_in_a_finger_that_will_not_extend(Rig& rig) {
  emu::AxisPlant& ax = rig.hal.plant.axis(kIndex);
  ax.x = 0.008;
  ax.open_at = 0.003;
  ax.stop_k = 20000.0;
  rig.hal.power_up();
  return ax;
}

// Runs, sending `keep_alive`, until the index's release has begun an ease (at most 5 s).
static void run_until_the_index_eases(Rig& rig, const Command& keep_alive) {
  for (int k = 0; k < 5000 && !rig.fw.axis(kIndex).easing; ++k) rig.run(0.001, &keep_alive);
}

// Homing cannot tell the end stop from a finger that will not extend (here 20 N/mm from
// 3 mm of stroke, the digit booted at 8 mm): it zeroes where the finger stops it, and used to
// stay OFF there, the gear keeping the homing's push on the finger (10.8 N). It eases off
// now; the homed release after that ends pushing the finger again, so it eases once more and
// rests there as open: the releases a host asks for later (reset(), STOP) leave it be, and
// the release after a grasp eases off the finger in the same way.
TEST(a_homing_stopped_by_a_finger_that_will_not_extend_eases_off_it) {
  Rig rig(true);
  emu::AxisPlant& ax = boot_the_index_in_a_finger_that_will_not_extend(rig);
  rig.send(Hello{kProtocolVersion});
  rig.send(Stop{});
  double peak = 0;
  for (int k = 0; k < 400; ++k) {
    rig.run(0.01);
    peak = std::max(peak, ax.open_push);
  }
  double zero_at = ax.x - rig.fw.axis(kIndex).position;  // where it homed: in the finger
  std::printf("  homing stopped by a finger: peak push %.2f N, %.2f N at rest; homed %.2f mm"
              " into the finger, resting %.2f mm clear of it\n", peak, ax.open_push,
              (0.003 - zero_at) * 1e3, (ax.x - 0.003) * 1e3);
  CHECK(has(rig.hal.events, "homed") && has(rig.hal.events, "eased"));
  CHECK(rig.fw.axis(kIndex).mode == Mode::OFF && rig.fw.axis(kIndex).rests_open);
  CHECK(zero_at > 0.002 && zero_at < 0.003);  // 3 mm short of the end stop
  CHECK(peak > 5.0);                 // it did push the finger ...
  CHECK(ax.open_push < 0.1 * peak);  // ... and no longer does
  CHECK(!(rig.fw.faults() & fault::STALL));
  rig.open_and_arm();                 // a host's reset(): ARM, then RELEASE until OFF
  auto release = Rig::command(Mode::RELEASE, 0.0f);
  rig.send(release);
  rig.run(2.0, &release);
  rig.send(Stop{});
  rig.run(2.0);
  CHECK(ax.open_push < 0.1 * peak);
  CHECK(rig.fw.axis(kIndex).mode == Mode::OFF);
  // A grasp moves it off that rest; the release after it eases off the finger again.
  rig.send(Arm{});
  auto close = Rig::command(Mode::POSITION, 0.006f, kIndex);
  rig.send(close);
  rig.run(2.0, &close);
  CHECK(!rig.fw.axis(kIndex).rests_open);
  rig.send(Stop{});
  double after = 0;
  for (int k = 0; k < 400; ++k) {
    rig.run(0.01);
    after = std::max(after, ax.open_push);
  }
  std::printf("  the release after a grasp: peak push %.2f N, %.2f N at rest\n", after,
              ax.open_push);
  CHECK(rig.fw.axis(kIndex).mode == Mode::OFF && rig.fw.axis(kIndex).rests_open);
  CHECK(ax.open_push < 0.1 * peak);
  CHECK(!(rig.fw.faults() & fault::STALL));
}

// A homed digit whose finger meets the nut just past where a release ends (0.3 mm from open;
// a finger that stiffened since homing, 20-100 N/mm): the release reaches its end pushing it
// and eases off rather than leaving that push. The filtered current alone lagged a stiff
// finger's push (2.41 N left at 100 N/mm, a review's probe); its last sample counts too.
TEST(a_release_that_ends_pushing_a_finger_eases_off_it) {
  double worst = 0, limit = 0;
  for (double k : {20000.0, 50000.0, 100000.0}) {
    for (double past_mm = 0.30; past_mm < 0.501; past_mm += 0.025) {
      Rig rig(true);
      emu::AxisPlant& ax = rig.hal.plant.axis(kIndex);
      rig.hal.power_up();
      rig.send(Hello{kProtocolVersion});
      rig.send(Stop{});
      rig.run(3.0);
      rig.send(Arm{});
      auto close = Rig::command(Mode::POSITION, 0.006f, kIndex);
      rig.send(close);
      rig.run(2.0, &close);
      double zero = ax.x - rig.fw.axis(kIndex).position;
      ax.open_at = zero + past_mm * 1e-3;
      ax.stop_k = k;
      rig.send(Stop{});
      rig.run(3.0);
      CHECK(rig.fw.axis(kIndex).mode == Mode::OFF);  // (stopped further out: STALL, eased)
      worst = std::max(worst, ax.open_push);
      limit = rig.fw.safety.release_push_share * params::kLinearForceMaxN;
    }
  }
  std::printf("  a finger 0.30-0.50 mm past a release's end, 20-100 N/mm: at most %.2f N left"
              " on it (the push that eases: %.2f N)\n", worst, limit);
  CHECK(worst < limit);
}

// An OFF asked for during an ease (a host driving other digits, this one OFF) used to end
// it where it was, the push it was backing off kept by the gear (a review's probe: 10.48 N
// after a homing stopped by a finger, 4.66 N after a release that ended pushing). It eases
// on; OFF then holds.
TEST(an_off_command_does_not_cut_an_ease_short) {
  Rig rig(true);
  emu::AxisPlant& ax = boot_the_index_in_a_finger_that_will_not_extend(rig);
  rig.open_and_arm();
  auto release = Rig::command(Mode::RELEASE, 0.0f);
  rig.send(release);
  run_until_the_index_eases(rig, release);
  CHECK(rig.fw.axis(kIndex).homed && rig.fw.axis(kIndex).easing);
  // The thumb held, the index OFF for `seconds`, then STOP: the push left on the finger.
  auto off_then_stop = [&](const char* during, double seconds) {
    auto others = Rig::command(Mode::POSITION, 0.0f, 0);
    rig.send(others);
    rig.run(seconds, &others);
    rig.send(Stop{});
    rig.run(3.0);
    std::printf("  OFF during %s, then STOP: %.2f N left on the finger\n", during,
                ax.open_push);
    return ax.open_push;
  };
  CHECK(off_then_stop("a homing's ease", 3.0) < 1.0);
  CHECK(rig.fw.axis(kIndex).mode == Mode::OFF && rig.fw.axis(kIndex).rests_open);
  // The same during the ease of a release that ended pushing the finger.
  rig.send(Arm{});
  auto close = Rig::command(Mode::POSITION, 0.006f, kIndex);
  rig.send(close);
  rig.run(2.0, &close);
  auto open = Rig::command(Mode::RELEASE, 0.0f, kIndex);
  rig.send(open);
  run_until_the_index_eases(rig, open);
  CHECK(rig.fw.axis(kIndex).easing);
  CHECK(!rig.fw.axis(kIndex).rests_open);  // not until the ease has eased
  CHECK(off_then_stop("a release's ease", 1.0) < 1.0);
  CHECK(rig.fw.axis(kIndex).mode == Mode::OFF);
}

// A homing's ease hands on to a release; a POSITION taken during that ease used to leave the
// hand-on armed, so a later STOP whose release stalled on a finger (STALL, then its ease) was
// released once more: two stalls, the 11.1 N push twice (a review's probe). A seized or
// blocked release is driven once.
TEST(a_command_during_a_homing_ease_leaves_no_release_behind) {
  Rig rig(true);
  emu::AxisPlant& ax = rig.hal.plant.axis(kIndex);
  ax.x = 0.008;
  rig.hal.power_up();
  rig.open_and_arm();
  auto release = Rig::command(Mode::RELEASE, 0.0f);
  rig.send(release);
  run_until_the_index_eases(rig, release);
  CHECK(rig.fw.axis(kIndex).homed && rig.fw.axis(kIndex).easing);
  auto move = Rig::command(Mode::POSITION, 0.008f, kIndex);
  rig.send(move);
  rig.run(2.0, &move);
  ax.open_at = ax.x - 0.004;  // a finger that will not extend, 4 mm short of open
  ax.stop_k = 20000.0;
  rig.hal.events.clear();
  rig.send(Stop{});
  rig.run(6.0);
  int stalls = 0;
  for (const auto& e : rig.hal.events) stalls += e == "stall";
  CHECK(stalls == 1);
  CHECK(rig.fw.axis(kIndex).mode == Mode::OFF);
  CHECK(ax.open_push < 1.0);
}
