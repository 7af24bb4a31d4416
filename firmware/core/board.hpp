// The board: what the core needs to know about motors, encoders and sense circuits, and the
// hardware abstraction (HAL) the Teensy entry point and the emulator implement.
#pragma once
#include <cstddef>
#include <cstdint>

#include "generated/glove_params.hpp"

namespace exo {

constexpr int kNAxes = 6;  // thumb, index, middle, ring, little, thumb_cmc (glove.device.ACTUATORS)
constexpr int kNFsr = 2;   // thumb, index fingertips
constexpr int kCmcAxis = 5;

// Motor: Pololu 12 V 1000:1 micro metal gearmotor with a 12 CPR magnetic encoder (Sec. 3).
// Stall current and torque are the datasheet's at 12 V; the lead-screw lead is chosen so the
// no-load speed equals glove_params' linear_speed_max_mm_s (a design estimate).
constexpr float kMotorNoLoadRpm = 32.0f;      // output shaft, 12 V
constexpr float kMotorStallCurrentA = 0.75f;  // 12 V
constexpr float kMotorResistanceOhm = params::kSupplyV / kMotorStallCurrentA;
constexpr float kLeadScrewLeadM = params::kLinearSpeedMaxMps / (kMotorNoLoadRpm / 60.0f);
constexpr float kCountsPerRev = float(params::kEncoderCpr) * params::kGearRatio;
constexpr float kCountsPerM = kCountsPerRev / kLeadScrewLeadM;
constexpr float kCountsPerRad = kCountsPerRev / 6.28318530718f;
// DRV8801 carrier: VPROPI about 500 mV/A into the 12-bit ADC at 3.3 V.
constexpr float kCurrentSenseVPerA = 0.5f;
constexpr float kAmpsPerCount =
    params::kAdcRefV / float((1 << params::kAdcBits) - 1) / kCurrentSenseVPerA;
constexpr uint16_t kAdcFullScale = uint16_t((1 << params::kAdcBits) - 1);
// Nominal force per amp before calibration: stall force 25 N (linear), 0.6 N*m (rotary).
constexpr float kNominalNPerA = 25.0f / kMotorStallCurrentA;
constexpr float kNominalNmPerA = 0.6f / kMotorStallCurrentA;

inline bool is_linear(int axis) { return axis != kCmcAxis; }

// What a simulation setting (SIM_SET) met: done, an argument out of range or a kind the
// emulator does not know (ACK BAD_VALUE), or a board without simulation (ACK UNSUPPORTED).
enum class SimResult : uint8_t { OK, BAD_VALUE, UNSUPPORTED };

class Hal {
 public:
  virtual ~Hal() = default;
  virtual uint64_t now_us() = 0;
  virtual int32_t encoder_counts(int axis) = 0;   // + is closing
  // Whether count 0 is each axis' open end from power-up on. A board's quadrature encoders
  // count from wherever power-up found the digit (a reset mid-grasp: a closed digit reads
  // 0), so the core homes each axis open to its end stop before it runs it. The
  // simulation's rig, which boots every episode with the hand at rest, open, says true.
  virtual bool encoders_absolute() { return false; }
  virtual uint16_t current_adc(int axis) = 0;     // magnitude (DRV8801 VPROPI)
  virtual uint16_t fsr_adc(int sensor) = 0;
  virtual void drive(int axis, float duty, bool enable) = 0;  // duty in [-1, 1], + closes
  virtual void write(const uint8_t* data, size_t n) = 0;
  // Optional: a load cell at the fingertip (calibration rig); false when absent.
  virtual bool load_cell_n(int axis, float& force_n) { (void)axis; (void)force_n; return false; }
  // Optional: emulator-only plant settings (SimKind, targets as on the wire); hardware has
  // none.
  virtual SimResult sim_set(uint8_t kind, uint8_t target, float value) {
    (void)kind; (void)target; (void)value; return SimResult::UNSUPPORTED;
  }
  // Safety-relevant events, for a log (emulator: stdout JSON lines).
  virtual void event(const char* name, int axis, uint64_t t_us, uint64_t detail_us) {
    (void)name; (void)axis; (void)t_us; (void)detail_us;
  }
};

}  // namespace exo
