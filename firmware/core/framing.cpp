#include "framing.hpp"

namespace exo::proto {

uint16_t crc16(const uint8_t* p, size_t n, uint16_t crc) {
  for (size_t i = 0; i < n; ++i) {
    crc ^= uint16_t(p[i]) << 8;
    for (int b = 0; b < 8; ++b) crc = (crc & 0x8000u) ? uint16_t((crc << 1) ^ kCrcPoly) : uint16_t(crc << 1);
  }
  return crc;
}

size_t cobs_encode(const uint8_t* in, size_t n, uint8_t* out, size_t cap) {
  if (cap == 0) return 0;
  size_t code_at = 0, o = 1;
  uint8_t code = 1;
  for (size_t i = 0; i < n; ++i) {
    if (in[i] == 0) {
      out[code_at] = code;
      code = 1;
      code_at = o++;
      if (o > cap) return 0;
    } else {
      if (o >= cap) return 0;
      out[o++] = in[i];
      if (++code == 0xFF) {
        out[code_at] = code;
        code = 1;
        code_at = o++;
        if (o > cap && i + 1 < n) return 0;
      }
    }
  }
  if (code_at >= cap) return 0;
  out[code_at] = code;
  return o;
}

size_t cobs_decode(const uint8_t* in, size_t n, uint8_t* out, size_t cap) {
  size_t i = 0, o = 0;
  while (i < n) {
    uint8_t code = in[i++];
    if (code == 0) return kCobsError;
    size_t run = size_t(code) - 1;
    if (run > n - i) return kCobsError;  // truncated block
    if (run > cap - o) return kCobsError;
    for (size_t k = 0; k < run; ++k) {
      if (in[i] == 0) return kCobsError;
      out[o++] = in[i++];
    }
    if (code != 0xFF && i < n) {
      if (o >= cap) return kCobsError;
      out[o++] = 0;
    }
  }
  return o;
}

}  // namespace exo::proto
