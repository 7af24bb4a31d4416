// Compile-only stand-in for PJRC's Encoder library.
#pragma once
#include <cstdint>
class Encoder {
 public:
  Encoder(uint8_t, uint8_t) {}
  int32_t read() { return 0; }
};
