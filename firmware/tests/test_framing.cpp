// CRC, COBS, frame building and the receiver's drop counters; every shared test vector.
#include <cstring>
#include <string>

#include "check.hpp"
#include "framing.hpp"
#include "text.hpp"
#include "vectors.hpp"

using namespace exo;
using namespace exo::proto;

TEST(crc16_check_value) {
  const char* s = "123456789";
  CHECK(crc16(reinterpret_cast<const uint8_t*>(s), 9) == 0x29B1);  // CRC-16/CCITT-FALSE check
}

TEST(cobs_known_blocks) {
  struct C { std::vector<uint8_t> in, out; };
  std::vector<C> cases = {
      {{0x00}, {0x01, 0x01}},
      {{0x00, 0x00}, {0x01, 0x01, 0x01}},
      {{0x11, 0x22, 0x00, 0x33}, {0x03, 0x11, 0x22, 0x02, 0x33}},
      {{0x11, 0x00, 0x00, 0x00}, {0x02, 0x11, 0x01, 0x01, 0x01}},
  };
  for (auto& c : cases) {
    uint8_t enc[16], dec[16];
    size_t n = cobs_encode(c.in.data(), c.in.size(), enc, sizeof(enc));
    CHECK(std::vector<uint8_t>(enc, enc + n) == c.out);
    size_t m = cobs_decode(enc, n, dec, sizeof(dec));
    CHECK(m == c.in.size() && std::memcmp(dec, c.in.data(), m) == 0);
  }
}

TEST(cobs_long_runs_round_trip) {
  std::vector<uint8_t> in(600);
  for (size_t i = 0; i < in.size(); ++i) in[i] = uint8_t(i % 7 == 0 ? 0 : (i * 31) | 1);
  for (size_t k = 250; k < 260; ++k) in[k] = 0x55;
  std::vector<uint8_t> enc(700), dec(700);
  size_t n = cobs_encode(in.data(), in.size(), enc.data(), enc.size());
  CHECK(n > 0);
  for (size_t i = 0; i < n; ++i) CHECK(enc[i] != 0);
  size_t m = cobs_decode(enc.data(), n, dec.data(), dec.size());
  CHECK(m == in.size() && std::memcmp(dec.data(), in.data(), m) == 0);
}

TEST(every_frame_vector_decodes_to_its_text_and_reencodes_to_its_bytes) {
  int frames = 0;
  for (const auto& v : test::read_vectors(EXO_VECTORS)) {
    if (v.kind != "frame") continue;
    ++frames;
    auto d = test::decode_stream(test::from_hex(v.hex), v.receiver == "device");
    CHECK(d.texts.size() == 1);
    if (d.texts.size() != 1) { std::printf("  vector %s\n", v.name.c_str()); continue; }
    if (d.texts[0] != v.rest) std::printf("  vector %s:\n    C++  %s\n    file %s\n", v.name.c_str(), d.texts[0].c_str(), v.rest.c_str());
    CHECK(d.texts[0] == v.rest);
    CHECK(d.reencoded[0] == v.hex);
  }
  CHECK(frames >= 10);
}

TEST(every_stream_vector_gives_its_counters) {
  int streams = 0;
  for (const auto& v : test::read_vectors(EXO_VECTORS)) {
    if (v.kind != "stream") continue;
    ++streams;
    auto d = test::decode_stream(test::from_hex(v.hex), v.receiver == "device");
    char got[160];
    std::snprintf(got, sizeof(got), "rx=%u crc=%u malformed=%u oversized=%u replayed=%u",
                  unsigned(d.stats.rx_frames), unsigned(d.stats.drop_crc), unsigned(d.stats.drop_malformed),
                  unsigned(d.stats.drop_oversized), unsigned(d.stats.drop_replayed));
    if (v.rest != got) std::printf("  stream %s: C++ %s, file %s\n", v.name.c_str(), got, v.rest.c_str());
    CHECK(v.rest == got);
  }
  CHECK(streams >= 8);
}

TEST(bytes_split_anywhere_decode_the_same) {
  Command c;
  for (int i = 0; i < 6; ++i) { c.mode[i] = 2; c.setpoint[i] = 0.001f * float(i); }
  uint8_t buf[kMaxWireBytes];
  size_t n = build_frame(c, 77, buf, sizeof(buf));
  for (size_t cut = 0; cut <= n; ++cut) {
    Receiver rx(true);
    int got = 0;
    auto on = [&](uint16_t seq, const auto&) { got += seq == 77; };
    rx.feed(buf, cut, on);
    rx.feed(buf + cut, n - cut, on);
    CHECK(got == 1);
  }
}

RUN_TESTS()
