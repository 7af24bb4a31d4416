// A firmware under test: the core, the emulator's plant and a simulated clock.
#pragma once
#include <string>
#include <vector>

#include "../emulator/plant.hpp"
#include "firmware.hpp"
#include "framing.hpp"

namespace exo::test {

struct RigHal : Hal {
  explicit RigHal(bool relative_encoders = false) : absolute(!relative_encoders) {}
  emu::Plant plant{emu::PlantConfig{}};
  uint64_t t_us = 1000000;
  std::vector<uint8_t> out;
  std::vector<std::string> events;
  uint64_t now_us() override { return t_us; }
  // Absolute (count 0 at the open end) unless a test asks for the board's relative counts,
  // which count from where power_up() found the digits.
  bool absolute;
  void power_up() { plant.power_up(); }
  int32_t encoder_counts(int a) override {
    return absolute ? plant.encoder(a) : plant.encoder_since_power_up(a);
  }
  bool encoders_absolute() override { return absolute; }
  uint16_t current_adc(int a) override { return plant.current_adc(a); }
  uint16_t fsr_adc(int s) override { return plant.fsr_adc(s); }
  bool motor_supply = true;  // false: the 12 V rail is off, the drivers move nothing
  void drive(int a, float d, bool en) override { plant.drive(a, d, en && motor_supply); }
  void write(const uint8_t* p, size_t n) override { out.insert(out.end(), p, p + n); }
  void event(const char* name, int, uint64_t, uint64_t) override { events.push_back(name); }
};

struct Rig {
  // relative_encoders: the board's counts from power-up (set the plant, then power_up()).
  explicit Rig(bool relative_encoders = false) : hal(relative_encoders) {}
  RigHal hal;
  Firmware fw{hal, "TEST-RIG", 7};
  uint16_t seq = 0;
  proto::Receiver host_rx{false};
  std::vector<proto::Telemetry> telemetry;
  std::vector<proto::Ack> acks;
  std::vector<proto::HelloReply> hello_replies;
  std::vector<proto::CalData> cal_data;

  template <class Msg> void send(const Msg& m, int seq_override = -1) {
    uint8_t buf[proto::kMaxWireBytes];
    size_t n = proto::build_frame(m, seq_override >= 0 ? uint16_t(seq_override) : seq++, buf, sizeof(buf));
    fw.on_rx(buf, n);
  }
  // Advances simulated time, stepping the plant at 1 kHz and polling the firmware.
  void run(double seconds, const proto::Command* keep_alive = nullptr) {
    int steps = int(seconds * 1000 + 0.5);
    for (int i = 0; i < steps; ++i) {
      hal.t_us += 1000;
      hal.plant.step(0.001);
      if (keep_alive && hal.t_us % 100000 == 0) send(*keep_alive);
      fw.poll();
    }
    host_rx.feed(hal.out.data(), hal.out.size(), [&](uint16_t, const auto& m) { collect(m); });
    hal.out.clear();
  }
  void collect(const proto::Telemetry& t) { telemetry.push_back(t); }
  void collect(const proto::Ack& a) { acks.push_back(a); }
  void collect(const proto::HelloReply& h) { hello_replies.push_back(h); }
  void collect(const proto::CalData& d) { cal_data.push_back(d); }
  template <class M> void collect(const M&) {}
  void open_and_arm() {
    proto::Hello h;
    h.protocol_version = proto::kProtocolVersion;
    send(h);
    send(proto::Arm{});
    run(0.01);
  }
  static proto::Command command(proto::Mode mode, float value, int axis = -1) {
    proto::Command c;
    for (int i = 0; i < kNAxes; ++i) {
      bool on = axis < 0 || axis == i;
      c.mode[i] = uint8_t(on ? mode : proto::Mode::OFF);
      c.setpoint[i] = on ? value : 0.0f;
    }
    return c;
  }
};

}  // namespace exo::test
