// Which SIM_SET settings the emulator takes (firmware/PROTOCOL.md, SimKind): a kind it knows,
// a target in that kind's range (0-5 actuators, 6-7 FSRs) and a value in range; anything
// else is BAD_VALUE. Shared by the emulator's HAL and the C++ tests.
#pragma once
#include <cstdint>

#include "../core/board.hpp"
#include "../core/generated/protocol_spec.hpp"

namespace exo::emu {

inline bool is_axis_target(uint8_t target) { return target < kNAxes; }
inline bool is_fsr_target(uint8_t target) {
  return target >= proto::kCalTargetFsrFirst && target < proto::kCalTargetFsrFirst + kNFsr;
}

inline SimResult check_sim_set(uint8_t kind, uint8_t target, float value) {
  using proto::SimKind;
  bool flag = value == 0 || value == 1;
  bool ok = false;
  switch (SimKind(kind)) {
    case SimKind::FSR_WEIGHT_G: ok = is_fsr_target(target) && value >= 0; break;
    case SimKind::LOAD_CELL_ANGLE_RAD: ok = is_axis_target(target); break;
    case SimKind::UNPLUG_S: ok = value > 0 && value <= 60; break;
    case SimKind::DIGIT_FREE:
    case SimKind::JAM: ok = is_axis_target(target) && flag; break;
    case SimKind::RESET_FIRMWARE:
    case SimKind::TELEMETRY_STALL_S: ok = value >= 0 && value <= 60; break;
    case SimKind::SENSOR_PIN: ok = (is_axis_target(target) || is_fsr_target(target)) && flag; break;
  }
  return ok ? SimResult::OK : SimResult::BAD_VALUE;  // a kind not listed: BAD_VALUE too
}

}  // namespace exo::emu
