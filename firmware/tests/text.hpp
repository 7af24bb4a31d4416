// Canonical text of messages and hex helpers, shared by the tests and the protocol tool.
#pragma once
#include <cstdint>
#include <cstdio>
#include <string>
#include <type_traits>
#include <vector>

#include "framing.hpp"

namespace exo::test {

struct Text {
  std::string s;
  void key(const char* k) { s += k; }
  template <class T> void num(T v) {
    char buf[64];
    if constexpr (std::is_floating_point_v<T>) std::snprintf(buf, sizeof(buf), "%.9g", double(v));
    else std::snprintf(buf, sizeof(buf), "%llu", (unsigned long long)v);
    s += buf;
  }
  void str(const char* k, const char* p, int n) {
    s += k;
    for (int i = 0; i < n && p[i]; ++i) s += p[i];
  }
};

inline std::vector<uint8_t> from_hex(const std::string& h) {
  std::vector<uint8_t> out;
  for (size_t i = 0; i + 1 < h.size(); i += 2) out.push_back(uint8_t(std::stoul(h.substr(i, 2), nullptr, 16)));
  return out;
}
inline std::string to_hex(const uint8_t* p, size_t n) {
  std::string s;
  char b[3];
  for (size_t i = 0; i < n; ++i) { std::snprintf(b, sizeof(b), "%02x", p[i]); s += b; }
  return s;
}

// Decodes a byte stream in either direction; returns "seq=N NAME ..." per accepted frame.
struct Decoded {
  std::vector<std::string> texts;
  std::vector<std::string> reencoded;  // hex of each accepted message built again
  proto::LinkStats stats;
};
inline Decoded decode_stream(const std::vector<uint8_t>& bytes, bool device_side) {
  Decoded d;
  proto::Receiver rx(device_side);
  rx.feed(bytes.data(), bytes.size(), [&](uint16_t seq, const auto& msg) {
    Text t;
    t.key("seq=");
    t.num(seq);
    t.key(" ");
    to_text(msg, t);
    d.texts.push_back(t.s);
    uint8_t buf[proto::kMaxWireBytes];
    size_t n = proto::build_frame(msg, seq, buf, sizeof(buf));
    d.reencoded.push_back(to_hex(buf, n));
  });
  d.stats = rx.stats();
  return d;
}

}  // namespace exo::test
