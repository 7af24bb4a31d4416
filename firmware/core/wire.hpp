// Little-endian byte writer and bounds-checked reader for message payloads.
#pragma once
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <cstring>

namespace exo::proto {

class Writer {
 public:
  Writer(uint8_t* buf, size_t cap) : buf_(buf), cap_(cap) {}
  void u8(uint8_t v) { put(&v, 1); }
  void u16(uint16_t v) { uint8_t b[2] = {uint8_t(v), uint8_t(v >> 8)}; put(b, 2); }
  void u32(uint32_t v) {
    uint8_t b[4];
    for (int i = 0; i < 4; ++i) b[i] = uint8_t(v >> (8 * i));
    put(b, 4);
  }
  void u64(uint64_t v) {
    uint8_t b[8];
    for (int i = 0; i < 8; ++i) b[i] = uint8_t(v >> (8 * i));
    put(b, 8);
  }
  void f32(float v) { uint32_t u; std::memcpy(&u, &v, 4); u32(u); }
  void bytes(const uint8_t* p, size_t n) { put(p, n); }
  size_t size() const { return len_; }
  bool ok() const { return ok_; }

 private:
  void put(const uint8_t* p, size_t n) {
    if (!ok_ || n > cap_ - len_) { ok_ = false; return; }
    std::memcpy(buf_ + len_, p, n);
    len_ += n;
  }
  uint8_t* buf_;
  size_t cap_;
  size_t len_ = 0;
  bool ok_ = true;
};

// Reads past the end, non-finite floats or bad text mark the reader bad; values read then
// are zero.
class Reader {
 public:
  Reader(const uint8_t* buf, size_t len) : buf_(buf), len_(len) {}
  uint8_t u8() { uint8_t b[1] = {0}; get(b, 1); return b[0]; }
  uint16_t u16() { uint8_t b[2] = {0, 0}; get(b, 2); return uint16_t(b[0] | (b[1] << 8)); }
  uint32_t u32() {
    uint8_t b[4] = {0, 0, 0, 0};
    get(b, 4);
    uint32_t v = 0;
    for (int i = 3; i >= 0; --i) v = (v << 8) | b[i];
    return v;
  }
  uint64_t u64() {
    uint8_t b[8] = {0};
    get(b, 8);
    uint64_t v = 0;
    for (int i = 7; i >= 0; --i) v = (v << 8) | b[i];
    return v;
  }
  float f32() {
    uint32_t u = u32();
    float v;
    std::memcpy(&v, &u, 4);
    if (!std::isfinite(v)) { ok_ = false; return 0.0f; }
    return v;
  }
  void bytes(uint8_t* p, size_t n) { get(p, n); }
  // A text field: printable ASCII without spaces (0x21-0x7E), then NUL padding to n bytes.
  void text(char* p, size_t n) {
    get(reinterpret_cast<uint8_t*>(p), n);
    size_t k = 0;
    while (k < n && p[k] >= 0x21 && p[k] <= 0x7E) ++k;
    while (k < n && p[k] == 0) ++k;
    if (k != n) { ok_ = false; std::memset(p, 0, n); }
  }
  // True when every read succeeded and the payload was consumed exactly.
  bool done() const { return ok_ && pos_ == len_; }
  bool ok() const { return ok_; }

 private:
  void get(uint8_t* p, size_t n) {
    if (!ok_ || n > len_ - pos_) { ok_ = false; std::memset(p, 0, n); return; }
    std::memcpy(p, buf_ + pos_, n);
    pos_ += n;
  }
  const uint8_t* buf_;
  size_t len_;
  size_t pos_ = 0;
  bool ok_ = true;
};

}  // namespace exo::proto
