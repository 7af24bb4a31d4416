// exo_emulator: the firmware core against the plant model, behind a pseudo-terminal, at the
// firmware's real rates. Prints one JSON line per event on stdout; the first is
//   {"event": "ready", "port": "/dev/pts/N", ...}
// Options: --seed N  --object-at F  --telemetry-hz N  --link PATH (symlink to the port)
//          --drive back-drivable|self-locking (the plant's drive: whether a load drives the
//          motor back; default back-drivable)
//          --device-id ID  --control-stdin  --reveal-truth (tests only: print the hidden
//          calibration truth as a {"event": "truth", ...} line before "ready"). Signals:
//          SIGUSR1 unplugs the link (closes the pty), SIGUSR2 plugs a new one in (new port,
//          same link symlink), SIGINT/SIGTERM exit.
// Fault injection (SimKind 10-13: firmware reset, telemetry stall, jammed actuator, sensor
// pinned at full scale) arrives as SIM_SET over the link or, with --control-stdin, as lines
// `sim KIND TARGET VALUE` on stdin: out of band, as a bench fixture would wire it.
#include <fcntl.h>
#include <poll.h>
#include <signal.h>
#include <termios.h>
#include <unistd.h>
#ifdef __linux__
#include <sys/prctl.h>
#endif

#include <cerrno>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <ctime>
#include <memory>
#include <string>

#include "../core/firmware.hpp"
#include "plant.hpp"
#include "sim_set.hpp"

namespace {

volatile sig_atomic_t g_stop = 0;
volatile sig_atomic_t g_unplug = 0;
volatile sig_atomic_t g_plug = 0;

uint64_t mono_us() {
  timespec ts;
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return uint64_t(ts.tv_sec) * 1000000u + uint64_t(ts.tv_nsec) / 1000u;
}

struct Pty {
  int master = -1;
  int slave = -1;  // held open so the master never sees a hang-up while the host is away
  std::string path;
  bool open_new() {
    master = posix_openpt(O_RDWR | O_NOCTTY | O_NONBLOCK);
    if (master < 0 || grantpt(master) != 0 || unlockpt(master) != 0) return false;
    const char* name = ptsname(master);
    if (!name) return false;
    path = name;
    slave = ::open(name, O_RDWR | O_NOCTTY | O_NONBLOCK);
    if (slave < 0) return false;
    termios t;
    if (tcgetattr(slave, &t) == 0) {
      cfmakeraw(&t);
      tcsetattr(slave, TCSANOW, &t);
    }
    return true;
  }
  void close_all() {
    if (slave >= 0) ::close(slave);
    if (master >= 0) ::close(master);
    slave = master = -1;
  }
};

class EmuHal : public exo::Hal {
 public:
  EmuHal(exo::emu::Plant& plant, Pty& pty) : plant_(plant), pty_(pty) {}
  uint64_t now_us() override { return mono_us(); }
  // As the board's quadrature encoders: counts since power-up, not from the open end, so
  // the core homes after every boot.
  int32_t encoder_counts(int axis) override { return plant_.encoder_since_power_up(axis); }
  void power_up() { plant_.power_up(); }
  uint16_t current_adc(int axis) override { return plant_.current_adc(axis); }
  uint16_t fsr_adc(int sensor) override { return plant_.fsr_adc(sensor); }
  void drive(int axis, float duty, bool enable) override { plant_.drive(axis, duty, enable); }
  void write(const uint8_t* data, size_t n) override {
    if (pty_.master < 0) return;  // unplugged
    // Telemetry stall: drop TELEMETRY frames (COBS code byte, then the type byte, never 0).
    if (n >= 2 && data[0] >= 2 && data[1] == uint8_t(exo::proto::MsgType::TELEMETRY) &&
        mono_us() < mute_telemetry_until_us) {
      ++telemetry_muted;
      return;
    }
    ssize_t w = ::write(pty_.master, data, n);
    if (w != ssize_t(n)) ++tx_dropped;
  }
  bool load_cell_n(int axis, float& force_n) override {
    force_n = float(plant_.load_cell_n(axis));
    return true;
  }
  // Targets as on the wire: 0-5 actuators, 6-7 FSRs; check_sim_set refuses the rest.
  exo::SimResult sim_set(uint8_t kind, uint8_t target, float value) override {
    exo::SimResult r = exo::emu::check_sim_set(kind, target, value);
    if (r != exo::SimResult::OK) return r;
    const int fsr = int(target) - exo::proto::kCalTargetFsrFirst;
    switch (exo::proto::SimKind(kind)) {
      case exo::proto::SimKind::FSR_WEIGHT_G: plant_.set_weight_g(fsr, value); break;
      case exo::proto::SimKind::LOAD_CELL_ANGLE_RAD: plant_.set_load_cell_angle(target, value); break;
      case exo::proto::SimKind::UNPLUG_S: unplug_for_s = value; break;
      case exo::proto::SimKind::DIGIT_FREE: plant_.set_object_in_way(target, value == 0); break;
      case exo::proto::SimKind::RESET_FIRMWARE:
        reset_pending = true;  // done by the main loop: the core may be mid-call here
        reset_link_gap_s = value;
        break;
      case exo::proto::SimKind::TELEMETRY_STALL_S:
        mute_telemetry_until_us = value > 0 ? mono_us() + uint64_t(double(value) * 1e6) : 0;
        break;
      case exo::proto::SimKind::JAM: plant_.axis(target).jammed = value == 1; break;
      case exo::proto::SimKind::SENSOR_PIN:
        if (exo::emu::is_axis_target(target)) plant_.axis(target).sense_stuck_high = value == 1;
        else plant_.set_fsr_stuck_high(fsr, value == 1);
        break;
    }
    return exo::SimResult::OK;
  }
  void event(const char* name, int axis, uint64_t t_us, uint64_t detail_us) override {
    std::printf("{\"event\": \"%s\", \"axis\": %d, \"t_us\": %llu, \"detail_us\": %llu, "
                "\"prev_poll_us\": %llu}\n",
                name, axis, (unsigned long long)t_us, (unsigned long long)detail_us,
                (unsigned long long)prev_poll_us);
    std::fflush(stdout);
  }
  uint32_t tx_dropped = 0;
  uint32_t telemetry_muted = 0;
  uint64_t mute_telemetry_until_us = 0;
  bool reset_pending = false;
  float reset_link_gap_s = 0;
  float unplug_for_s = 0;
  uint64_t prev_poll_us = 0;  // when the main loop last called Firmware::poll()

 private:
  exo::emu::Plant& plant_;
  Pty& pty_;
};

void print_ready(const Pty& pty, const std::string& link, const char* id) {
  std::printf("{\"event\": \"ready\", \"port\": \"%s\", \"link\": \"%s\", \"device_id\": \"%s\", "
              "\"pid\": %d, \"t_us\": %llu}\n",
              pty.path.c_str(), link.c_str(), id, int(getpid()), (unsigned long long)mono_us());
  std::fflush(stdout);
}

bool update_link(const std::string& link, const std::string& target) {
  if (link.empty()) return true;
  std::string tmp = link + ".tmp";
  ::unlink(tmp.c_str());
  if (::symlink(target.c_str(), tmp.c_str()) != 0) return false;
  return ::rename(tmp.c_str(), link.c_str()) == 0;
}

void apply_telemetry_rate(exo::Firmware& fw, int telemetry_hz) {
  if (telemetry_hz <= 0) return;
  // As if the host had sent SET_TELEMETRY: apply through the protocol itself.
  exo::proto::SetTelemetry m;
  m.rate_hz = uint16_t(telemetry_hz);
  uint8_t buf[exo::proto::kMaxWireBytes];
  size_t n = exo::proto::build_frame(m, 0, buf, sizeof(buf));
  fw.on_rx(buf, n);
  fw.poll();
}

uint32_t new_boot_id() { return uint32_t(mono_us() ^ (uint64_t(getpid()) << 16)); }

// Out-of-band control on stdin: `sim KIND TARGET VALUE` lines.
struct StdinControl {
  bool enabled = false;
  std::string line;
  void poll_lines(EmuHal& hal) {
    if (!enabled) return;
    char buf[256];
    for (;;) {
      ssize_t n = ::read(0, buf, sizeof(buf));
      if (n <= 0) {
        if (n == 0) enabled = false;  // EOF: the controlling process went away
        return;
      }
      for (ssize_t k = 0; k < n; ++k) {
        if (buf[k] != '\n') { if (line.size() < 200) line += buf[k]; continue; }
        handle(hal);
        line.clear();
      }
    }
  }
  void handle(EmuHal& hal) {
    unsigned kind = 0, target = 0;
    float value = 0;
    bool ok = std::sscanf(line.c_str(), "sim %u %u %f", &kind, &target, &value) == 3 &&
              kind < 256 && target < 256 &&
              hal.sim_set(uint8_t(kind), uint8_t(target), value) == exo::SimResult::OK;
    std::printf("{\"event\": \"injected\", \"kind\": %u, \"target\": %u, \"value\": %g, "
                "\"ok\": %s, \"t_us\": %llu}\n",
                kind, target, double(value), ok ? "true" : "false", (unsigned long long)mono_us());
    std::fflush(stdout);
  }
};

// Test-only: the hidden ground truth a calibration must recover, as one JSON line.
void print_truth(exo::emu::Plant& plant) {
  using exo::emu::Plant;
  std::printf("{\"event\": \"truth\", \"force_per_amp\": [");
  for (int i = 0; i < exo::kNAxes; ++i)
    std::printf("%s%.9g", i ? ", " : "", plant.axis(i).force_per_amp);
  std::printf("], \"force_quadratic_per_a\": [");
  for (int i = 0; i < exo::kNAxes; ++i)
    std::printf("%s%.9g", i ? ", " : "", plant.axis(i).force_quadratic);
  std::printf("], \"cmc_lever_m\": %.9g, \"fsr_us_per_n\": %.9g, \"fsr_curvature_per_n\": %.9g, "
              "\"fsr_break_n\": %.9g, \"fsr_noise_rel\": %.9g, \"load_cell_noise_n\": %.9g, "
              "\"current_noise_a\": %.9g}\n",
              Plant::kCmcLeverM, Plant::kFsrUsPerN, Plant::kFsrCurvaturePerN, Plant::kFsrBreakN,
              plant.config().fsr_noise, Plant::kLoadCellNoiseN, plant.config().current_noise_a);
  std::fflush(stdout);
}

}  // namespace

int main(int argc, char** argv) {
  exo::emu::PlantConfig cfg;
  std::string link;
  std::string device_id = "EXOGLOVE-EMU-001";
  int telemetry_hz = 0;
  StdinControl control;
  bool reveal_truth = false;
  for (int i = 1; i < argc; ++i) {
    std::string a = argv[i];
    auto next = [&]() -> const char* {
      if (i + 1 >= argc) { std::fprintf(stderr, "exo_emulator: %s needs a value\n", a.c_str()); std::exit(2); }
      return argv[++i];
    };
    if (a == "--seed") cfg.seed = uint32_t(std::strtoul(next(), nullptr, 10));
    else if (a == "--object-at") cfg.object_at = std::strtod(next(), nullptr);
    else if (a == "--telemetry-hz") telemetry_hz = std::atoi(next());
    else if (a == "--link") link = next();
    else if (a == "--device-id") device_id = next();
    else if (a == "--control-stdin") control.enabled = true;
    else if (a == "--reveal-truth") reveal_truth = true;
    else if (a == "--drive") {
      std::string d = next();
      if (d != "back-drivable" && d != "self-locking") {
        std::fprintf(stderr, "exo_emulator: --drive must be back-drivable or self-locking, "
                             "got %s\n", d.c_str());
        return 2;
      }
      cfg.self_locking = d == "self-locking";
    }
    else { std::fprintf(stderr, "exo_emulator: unknown option %s\n", a.c_str()); return 2; }
  }
  if (telemetry_hz < 0 || telemetry_hz > int(exo::proto::kTelemetryHzMax)) {
    std::fprintf(stderr, "exo_emulator: --telemetry-hz must be in 1..%d, got %d\n",
                 int(exo::proto::kTelemetryHzMax), telemetry_hz);
    return 2;
  }
  if (!(cfg.object_at > 0.05 && cfg.object_at <= 1.5)) {
    std::fprintf(stderr, "exo_emulator: --object-at must be in (0.05, 1.5], got %g\n", cfg.object_at);
    return 2;
  }
#ifdef __linux__
  prctl(PR_SET_PDEATHSIG, SIGTERM);  // never outlive the launching process
#endif
  signal(SIGINT, [](int) { g_stop = 1; });
  signal(SIGTERM, [](int) { g_stop = 1; });
  signal(SIGUSR1, [](int) { g_unplug = 1; });
  signal(SIGUSR2, [](int) { g_plug = 1; });
  signal(SIGPIPE, SIG_IGN);

  Pty pty;
  if (!pty.open_new()) { std::perror("exo_emulator: pseudo-terminal"); return 1; }
  if (!update_link(link, pty.path)) { std::perror("exo_emulator: --link"); return 1; }
  exo::emu::Plant plant(cfg);
  if (reveal_truth) print_truth(plant);
  EmuHal hal(plant, pty);
  hal.power_up();
  auto fw = std::make_unique<exo::Firmware>(hal, device_id.c_str(), new_boot_id());
  apply_telemetry_rate(*fw, telemetry_hz);
  if (control.enabled) fcntl(0, F_SETFL, fcntl(0, F_GETFL) | O_NONBLOCK);
  print_ready(pty, link, device_id.c_str());

  const uint64_t plant_dt_us = 1000;  // 1 kHz plant integration
  uint64_t plant_t = mono_us();
  uint64_t replug_at = 0;
  uint8_t rx[512];
  while (!g_stop) {
    control.poll_lines(hal);
    if (hal.reset_pending) {
      // The core restarts as after power-up: new boot id, disarmed, RESET until a HELLO. The
      // motor drivers lose their enable at once; the fingers stay where they are (no
      // back-drive). A native-USB board also drops off the bus for a while.
      hal.reset_pending = false;
      for (int i = 0; i < exo::kNAxes; ++i) plant.drive(i, 0.0f, false);
      hal.power_up();  // the encoders count from where the fingers are now
      uint32_t boot_id = new_boot_id();
      fw = std::make_unique<exo::Firmware>(hal, device_id.c_str(), boot_id);
      apply_telemetry_rate(*fw, telemetry_hz);
      hal.event("reset", -1, mono_us(), boot_id);
      if (hal.reset_link_gap_s > 0) hal.unplug_for_s = hal.reset_link_gap_s;
    }
    if (hal.unplug_for_s > 0) {
      replug_at = mono_us() + uint64_t(hal.unplug_for_s * 1e6f);
      hal.unplug_for_s = 0;
      g_unplug = 1;
    }
    if (g_unplug) {
      g_unplug = 0;
      pty.close_all();
      hal.event("unplugged", -1, mono_us(), 0);
    }
    if ((g_plug || (replug_at && mono_us() >= replug_at)) && pty.master < 0) {
      g_plug = 0;
      replug_at = 0;
      if (!pty.open_new() || !update_link(link, pty.path)) { std::perror("exo_emulator: replug"); return 1; }
      print_ready(pty, link, device_id.c_str());
    }
    if (pty.master >= 0) {
      pollfd p{pty.master, POLLIN, 0};
      ::poll(&p, 1, 1);  // up to 1 ms for the host
    } else {
      usleep(1000);
    }
    uint64_t now = mono_us();
    while (plant_t + plant_dt_us <= now) {
      plant.step(plant_dt_us * 1e-6);
      plant_t += plant_dt_us;
    }
    // What the host sent is read just before the firmware checks its watchdog, as a
    // board's USB interrupt would have taken it: this process, descheduled after an empty
    // wait, would otherwise count frames queued meanwhile as the host's silence.
    for (int k = 0; k < 8 && pty.master >= 0; ++k) {
      ssize_t n = ::read(pty.master, rx, sizeof(rx));
      if (n <= 0) break;
      fw->on_rx(rx, size_t(n));
    }
    uint64_t poll_at = mono_us();
    fw->poll();
    hal.prev_poll_us = poll_at;
  }
  pty.close_all();
  if (!link.empty()) ::unlink(link.c_str());
  return 0;
}
