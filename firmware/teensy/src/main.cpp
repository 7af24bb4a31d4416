// Teensy 4.1 entry point: binds the portable core (firmware/core) to pins, ADC, quadrature
// encoders and the DRV8801 drivers, and to USB serial. All control, protocol and safety logic
// is in the core; this file only moves numbers in and out.
#include <Arduino.h>
#include <Encoder.h>

#include "firmware.hpp"

namespace {

// Pin map (board rev A). Order: thumb, index, middle, ring, little, thumb_cmc.
constexpr uint8_t kPwmPin[exo::kNAxes] = {2, 3, 4, 5, 6, 7};          // DRV8801 ENABLE (PWM)
constexpr uint8_t kPhasePin[exo::kNAxes] = {24, 25, 26, 27, 28, 29};  // DRV8801 PHASE (direction)
constexpr uint8_t kSleepPin = 30;                                     // DRV8801 nSLEEP, all drivers
constexpr uint8_t kSensePin[exo::kNAxes] = {A0, A1, A2, A3, A4, A5};  // DRV8801 VPROPI
constexpr uint8_t kFsrPin[exo::kNFsr] = {A6, A7};                     // FSR-402 dividers
constexpr uint32_t kPwmHz = 20000;
constexpr int kPwmBits = 12;

Encoder g_enc[exo::kNAxes] = {Encoder(31, 32), Encoder(33, 34), Encoder(35, 36),
                              Encoder(37, 38), Encoder(39, 40), Encoder(41, 8)};

class TeensyHal : public exo::Hal {
 public:
  uint64_t now_us() override {
    // micros() wraps every 71 minutes; extend it to 64 bits.
    uint32_t t = micros();
    if (t < last_) high_ += 1ull << 32;
    last_ = t;
    return high_ | t;
  }
  int32_t encoder_counts(int axis) override { return g_enc[axis].read(); }
  uint16_t current_adc(int axis) override { return uint16_t(analogRead(kSensePin[axis])); }
  uint16_t fsr_adc(int sensor) override { return uint16_t(analogRead(kFsrPin[sensor])); }
  void drive(int axis, float duty, bool enable) override {
    if (!enable) duty = 0;
    digitalWriteFast(kPhasePin[axis], duty >= 0 ? HIGH : LOW);
    float mag = duty >= 0 ? duty : -duty;
    if (mag > 1) mag = 1;
    analogWrite(kPwmPin[axis], int(mag * float((1 << kPwmBits) - 1)));
  }
  void write(const uint8_t* data, size_t n) override {
    // Never block the control loop on a host that stopped reading: drop the frame instead.
    if (size_t(Serial.availableForWrite()) >= n) Serial.write(data, n);
  }

 private:
  uint32_t last_ = 0;
  uint64_t high_ = 0;
};

TeensyHal g_hal;
exo::Firmware* g_fw = nullptr;

uint32_t boot_id() {
  // Differs per power-up: the host notices a restart (Fault.RESET).
  uint32_t seed = 0;
  for (int i = 0; i < 32; ++i) seed = (seed << 1) ^ uint32_t(analogRead(kFsrPin[0]) & 1) ^ micros();
  return seed ^ HW_OCOTP_CFG1;
}

}  // namespace

void setup() {
  pinMode(kSleepPin, OUTPUT);
  digitalWriteFast(kSleepPin, LOW);  // drivers asleep until the core is running
  analogReadResolution(exo::params::kAdcBits);
  analogWriteResolution(kPwmBits);
  for (int i = 0; i < exo::kNAxes; ++i) {
    pinMode(kPhasePin[i], OUTPUT);
    pinMode(kPwmPin[i], OUTPUT);
    analogWriteFrequency(kPwmPin[i], kPwmHz);
    analogWrite(kPwmPin[i], 0);
  }
  Serial.begin(115200);  // USB CDC: the rate is ignored
  char id[exo::proto::kDeviceIdBytes + 1];
  snprintf(id, sizeof(id), "EXOGLOVE-%07lX", (unsigned long)(HW_OCOTP_CFG0 & 0xFFFFFFFu));
  static exo::Firmware fw(g_hal, id, boot_id());
  g_fw = &fw;
  digitalWriteFast(kSleepPin, HIGH);  // the core keeps every axis OFF until armed
}

void loop() {
  uint8_t buf[64];
  int n = Serial.available();
  while (n > 0) {
    int got = Serial.readBytes(reinterpret_cast<char*>(buf), n > int(sizeof(buf)) ? int(sizeof(buf)) : n);
    if (got <= 0) break;
    g_fw->on_rx(buf, size_t(got));
    n -= got;
  }
  g_fw->poll();
}
