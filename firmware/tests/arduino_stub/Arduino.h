// Compile-only stand-in for the Arduino/Teensyduino API used by firmware/teensy/src/main.cpp,
// so the host build checks that the board entry point still matches the core's interfaces.
#pragma once
#include <cstddef>
#include <cstdint>
#include <cstdio>

#define HIGH 1
#define LOW 0
#define OUTPUT 1
enum : uint8_t { A0 = 14, A1, A2, A3, A4, A5, A6, A7 };
extern volatile uint32_t HW_OCOTP_CFG0, HW_OCOTP_CFG1;
uint32_t micros();
void pinMode(uint8_t, uint8_t);
void digitalWriteFast(uint8_t, uint8_t);
int analogRead(uint8_t);
void analogWrite(uint8_t, int);
void analogReadResolution(int);
void analogWriteResolution(int);
void analogWriteFrequency(uint8_t, uint32_t);
struct SerialStub {
  void begin(uint32_t);
  int available();
  int availableForWrite();
  int readBytes(char*, int);
  size_t write(const uint8_t*, size_t);
};
extern SerialStub Serial;
