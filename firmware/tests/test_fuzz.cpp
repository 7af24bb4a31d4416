// Randomized frame-parser test under ASan + UBSan: random bytes, truncated and mutated valid
// frames into the receiver and into the whole firmware, and structure-aware frames (valid
// COBS and CRC around random payloads of every message type, special floats included) into
// the firmware and the host-side receiver. No crash, no out-of-bounds access, every block
// accounted for, and the supervisor's invariants hold whatever arrives.
//
// EXO_FUZZ_SCALE=N multiplies every case count (bench/fuzz_long.py runs it long);
// EXO_FUZZ_SEED=S changes the seeds. Each test prints `fuzz_cases NAME COUNT`.
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <limits>
#include <random>
#include <vector>

#include "check.hpp"
#include "sim_rig.hpp"

using namespace exo;
using namespace exo::proto;

static long env_long(const char* name, long fallback) {
  const char* v = std::getenv(name);
  if (!v || !*v) return fallback;
  long x = std::strtol(v, nullptr, 10);
  return x > 0 ? x : fallback;
}
static long scale() { static long s = env_long("EXO_FUZZ_SCALE", 1); return s; }
static uint32_t seed(uint32_t base) { return base + uint32_t(env_long("EXO_FUZZ_SEED", 0)); }
static void report(const char* name, long cases) {
  std::printf("fuzz_cases %s %ld\n", name, cases);
}

static std::vector<uint8_t> valid_frame(std::mt19937& rng, uint16_t seq) {
  uint8_t buf[kMaxWireBytes];
  size_t n = 0;
  switch (rng() % 4) {
    case 0: { Command c; for (int i = 0; i < 6; ++i) { c.mode[i] = uint8_t(rng() % 5); c.setpoint[i] = float(rng() % 1000) * 1e-4f; } n = build_frame(c, seq, buf, sizeof(buf)); break; }
    case 1: { CalTable t; t.target = uint8_t(rng() % 10); t.n_points = uint8_t(rng() % 20); for (int i = 0; i < 16; ++i) { t.x[i] = float(i); t.y[i] = float(rng() % 50); } n = build_frame(t, seq, buf, sizeof(buf)); break; }
    case 2: { CalRequest r; r.kind = uint8_t(rng() % 4); r.target = uint8_t(rng() % 10); n = build_frame(r, seq, buf, sizeof(buf)); break; }
    default: { Heartbeat h; n = build_frame(h, seq, buf, sizeof(buf)); break; }
  }
  return std::vector<uint8_t>(buf, buf + n);
}

TEST(random_bytes_never_crash_the_receiver) {
  std::mt19937 rng(seed(1234));
  Receiver rx(true);
  std::vector<uint8_t> data(4096);
  const long rounds = 300 * scale();
  report("random_bytes_4k_blocks", rounds);
  for (long round = 0; round < rounds; ++round) {
    for (auto& b : data) b = uint8_t(rng() % 7 == 0 ? 0 : rng());
    rx.feed(data.data(), data.size(), [](uint16_t, const auto&) {});
  }
  CHECK(rx.stats().drop_malformed + rx.stats().drop_crc + rx.stats().drop_oversized > 0);
}

TEST(mutated_and_truncated_frames_are_dropped_or_accepted_whole) {
  std::mt19937 rng(seed(99));
  test::Rig rig;
  rig.open_and_arm();
  uint16_t seq = 10;
  long accepted = 0, sent = 0;
  const long n_cases = 20000 * scale();
  report("mutated_valid_frames", n_cases);
  for (long i = 0; i < n_cases; ++i) {
    std::vector<uint8_t> f = valid_frame(rng, seq++);
    int how = int(rng() % 4);
    if (how == 1) f[rng() % (f.size() - 1)] ^= uint8_t(1u << (rng() % 8));  // bit flip
    if (how == 2) { f.resize(rng() % f.size()); f.push_back(0); }             // truncation
    if (how == 3) f.insert(f.begin() + long(rng() % f.size()), uint8_t(rng() | 1));  // insertion
    ++sent;
    Receiver rx(true);
    rx.feed(f.data(), f.size(), [&](uint16_t, const auto&) { ++accepted; });
    rig.fw.on_rx(f.data(), f.size());
    if (i % 50 == 0) rig.run(0.01);
  }
  const LinkStats& s = rig.fw.link_stats();
  CHECK(accepted > 1000);
  CHECK(s.rx_frames > 1000);
  CHECK(s.drop_crc + s.drop_malformed > 1000);
}

TEST(oversized_runs_and_noise_then_a_good_frame_still_parses) {
  std::mt19937 rng(5);
  Receiver rx(true);
  std::vector<uint8_t> junk(5000);
  for (auto& b : junk) b = uint8_t(rng() | 1);
  rx.feed(junk.data(), junk.size(), [](uint16_t, const auto&) {});
  auto f = valid_frame(rng, 1);
  std::vector<uint8_t> all{0};
  all.insert(all.end(), f.begin(), f.end());
  int got = 0;
  rx.feed(all.data(), all.size(), [&](uint16_t, const auto&) { ++got; });
  CHECK(rx.stats().drop_oversized == 1);
  CHECK(got == 1 || rx.stats().drop_malformed == 1);
}

// A frame with valid COBS and CRC around whatever payload: gets past the link checks into
// the payload decoder and the message handlers.
static std::vector<uint8_t> crc_valid_frame(uint8_t type, uint16_t seq, const std::vector<uint8_t>& payload) {
  std::vector<uint8_t> raw{type, uint8_t(seq), uint8_t(seq >> 8)};
  raw.insert(raw.end(), payload.begin(), payload.end());
  uint16_t crc = crc16(raw.data(), raw.size());
  raw.push_back(uint8_t(crc));
  raw.push_back(uint8_t(crc >> 8));
  std::vector<uint8_t> out(raw.size() + raw.size() / 254 + 2);
  size_t m = cobs_encode(raw.data(), raw.size(), out.data(), out.size());
  out.resize(m);
  out.push_back(0);
  return out;
}

static const uint8_t kHostTypes[] = {1, 2, 3, 4, 5, 6, 7, 8, 9, 10};
static const uint8_t kDeviceTypes[] = {129, 130, 131, 132, 133};
static size_t payload_size(uint8_t type) {
  switch (type) {
    case 1: return Hello::kPayloadBytes;         case 2: return Arm::kPayloadBytes;
    case 3: return Command::kPayloadBytes;       case 4: return Heartbeat::kPayloadBytes;
    case 5: return Stop::kPayloadBytes;          case 6: return SetTelemetry::kPayloadBytes;
    case 7: return CalTable::kPayloadBytes;      case 8: return CalRequest::kPayloadBytes;
    case 9: return SimSet::kPayloadBytes;        case 10: return Ping::kPayloadBytes;
    case 129: return HelloReply::kPayloadBytes;  case 130: return Telemetry::kPayloadBytes;
    case 131: return Ack::kPayloadBytes;         case 132: return CalData::kPayloadBytes;
    case 133: return Pong::kPayloadBytes;
    default: return 0;
  }
}

// Random payload bytes, with float-aligned slots often set to special values.
static std::vector<uint8_t> fuzz_payload(std::mt19937& rng, size_t n) {
  static const float specials[] = {0.0f, -0.0f, 1.0f, -1.0f, 13.0f, 13.0001f, 1e30f, -1e30f,
                                   std::numeric_limits<float>::denorm_min(),
                                   std::numeric_limits<float>::max(),
                                   std::numeric_limits<float>::infinity(),
                                   std::numeric_limits<float>::quiet_NaN(), 0.35f, 0.02f};
  std::vector<uint8_t> p(n);
  for (auto& b : p) b = uint8_t(rng());
  for (size_t k = 0; k + 4 <= n; k += 4) {
    if (rng() % 3 == 0) {
      float f = specials[rng() % (sizeof(specials) / sizeof(specials[0]))];
      std::memcpy(&p[k], &f, 4);
    }
  }
  for (size_t k = 0; k < n; ++k)
    if (rng() % 8 == 0) p[k] = uint8_t(rng() % 20);  // small enums, counts, targets
  return p;
}

static bool within_supervisor_limits(const Firmware& fw) {
  for (int i = 0; i < kNAxes; ++i) {
    const AxisState& a = fw.axis(i);
    if (!std::isfinite(a.setpoint) || !std::isfinite(a.duty)) return false;
    if (a.duty < -1.0f || a.duty > 1.0f) return false;
    float lim = is_linear(i) ? params::kLinearForceMaxN : params::kRotaryTorqueMaxNm;
    if (a.mode == Mode::FORCE && (a.setpoint < 0 || a.setpoint > lim)) return false;
    if (a.mode == Mode::POSITION &&
        (a.setpoint < params::kPositionMin[i] || a.setpoint > params::kPositionMax[i])) return false;
    if (uint8_t(a.mode) > uint8_t(Mode::RELEASE)) return false;
  }
  return fw.telemetry_hz() >= 1 && fw.telemetry_hz() <= kTelemetryHzMax;
}

TEST(crc_valid_frames_of_every_type_keep_the_supervisor_invariants) {
  std::mt19937 rng(seed(4242));
  test::Rig rig;
  rig.open_and_arm();
  uint16_t seq = 100;
  long blocks = 0;
  const long n_cases = 20000 * scale();
  report("crc_valid_frames_to_firmware", n_cases);
  bool invariants = true;
  for (long i = 0; i < n_cases; ++i) {
    uint8_t type;
    int pick = int(rng() % 10);
    if (pick < 7) type = kHostTypes[rng() % sizeof(kHostTypes)];
    else if (pick < 9) type = kDeviceTypes[rng() % sizeof(kDeviceTypes)];  // wrong direction
    else type = uint8_t(rng());
    size_t n = payload_size(type);
    if (rng() % 6 == 0) n = size_t(rng() % 160);   // wrong size
    auto f = crc_valid_frame(type, rng() % 5 == 0 ? uint16_t(rng()) : seq++, fuzz_payload(rng, n));
    if (f.size() > kMaxWireBytes) continue;
    ++blocks;
    rig.fw.on_rx(f.data(), f.size());
    if (i % 20 == 0) {
      rig.run(0.005);
      rig.hal.out.clear();
    }
    if (i % 2000 == 0) rig.open_and_arm();          // keep it armed so commands act
    invariants = invariants && within_supervisor_limits(rig.fw);
  }
  rig.run(0.01);
  CHECK(invariants);
  const LinkStats& s = rig.fw.link_stats();
  long accounted = long(s.rx_frames) + s.drop_crc + s.drop_malformed + s.drop_oversized + s.drop_replayed;
  CHECK(s.rx_frames > 1000);
  CHECK(s.drop_malformed > 100);
  CHECK(s.drop_crc == 0);
  // Counters saturate at 65535; below that, every block is accounted for.
  if (s.drop_malformed < UINT16_MAX && s.drop_replayed < UINT16_MAX)
    CHECK(accounted >= blocks);
}

TEST(crc_valid_device_frames_never_crash_the_host_receiver) {
  std::mt19937 rng(seed(777));
  Receiver rx(false);
  long accepted = 0, blocks = 0;
  const long n_cases = 20000 * scale();
  report("crc_valid_frames_to_host_receiver", n_cases);
  uint16_t seq = 0;
  for (long i = 0; i < n_cases; ++i) {
    uint8_t type = rng() % 4 ? kDeviceTypes[rng() % sizeof(kDeviceTypes)] : uint8_t(rng());
    size_t n = payload_size(type);
    if (rng() % 6 == 0) n = size_t(rng() % 160);
    auto f = crc_valid_frame(type, seq++, fuzz_payload(rng, n));
    if (f.size() > kMaxWireBytes) continue;
    ++blocks;
    rx.feed(f.data(), f.size(), [&](uint16_t, const auto& m) {
      ++accepted;
      using M = std::decay_t<decltype(m)>;
      if constexpr (std::is_same_v<M, Telemetry>)
        for (int k = 0; k < kNAxes; ++k) CHECK(std::isfinite(m.force[k]) && std::isfinite(m.position[k]));
    });
  }
  CHECK(accepted > 1000);
  CHECK(rx.stats().drop_malformed > 100);
}

RUN_TESTS()
