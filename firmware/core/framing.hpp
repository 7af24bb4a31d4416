// Framing: CRC-16/CCITT-FALSE, COBS with a 0x00 delimiter, a receiver that drops and counts
// oversized, corrupted, malformed and replayed frames (spec: firmware/PROTOCOL.md).
#pragma once
#include <cstddef>
#include <cstdint>
#include <type_traits>

#include "generated/protocol_spec.hpp"

namespace exo::proto {

constexpr size_t kMaxEncodedBytes = kMaxFrameBytes + kMaxFrameBytes / 254 + 1;
constexpr size_t kMaxWireBytes = kMaxEncodedBytes + 1;  // with the delimiter

uint16_t crc16(const uint8_t* p, size_t n, uint16_t crc = kCrcInit);
// COBS-encodes n bytes into out (no delimiter). Returns the length, or 0 if cap is too small.
size_t cobs_encode(const uint8_t* in, size_t n, uint8_t* out, size_t cap);
// Decodes one COBS block (no delimiter). Returns the length, or SIZE_MAX when invalid.
size_t cobs_decode(const uint8_t* in, size_t n, uint8_t* out, size_t cap);
constexpr size_t kCobsError = SIZE_MAX;

// Counters saturate instead of wrapping.
struct LinkStats {
  uint32_t rx_frames = 0;      // accepted frames
  uint16_t drop_crc = 0;       // CRC mismatch
  uint16_t drop_malformed = 0; // empty, bad COBS, shorter than 5 bytes, unknown type, wrong
                               // direction, wrong payload size, non-finite float, bad text
  uint16_t drop_oversized = 0; // longer than kMaxFrameBytes before a delimiter
  uint16_t drop_replayed = 0;  // sequence number not newer than the last accepted
};

inline void bump(uint16_t& c) { if (c != UINT16_MAX) ++c; }

inline bool sent_by_host(uint8_t type) { return (type & 0x80u) == 0; }

// Sequence window: a frame is fresh if (seq - last) mod 2^16 lies in [1, kReplayWindow).
class SeqFilter {
 public:
  bool fresh(uint16_t seq) const {
    if (!have_) return true;
    uint16_t d = uint16_t(seq - last_);
    return d != 0 && d < kReplayWindow;
  }
  void accept(uint16_t seq) { last_ = seq; have_ = true; }
  void reset() { have_ = false; }
  // The last accepted seq (0 before any): TELEMETRY.last_rx_seq, where a new host starts from.
  uint16_t last() const { return have_ ? last_ : 0; }

 private:
  uint16_t last_ = 0;
  bool have_ = false;
};

// Stream receiver for one direction. feed() calls visitor(seq, msg) for each accepted message.
class Receiver {
 public:
  explicit Receiver(bool device_side) : device_side_(device_side) {}

  template <class Visitor>
  void feed(const uint8_t* data, size_t n, Visitor&& visitor) {
    for (size_t i = 0; i < n; ++i) {
      uint8_t b = data[i];
      if (b != 0) {
        if (overflow_) continue;
        if (len_ == sizeof(enc_)) { overflow_ = true; bump(stats_.drop_oversized); continue; }
        enc_[len_++] = b;
        continue;
      }
      size_t len = len_;
      bool overflow = overflow_;
      len_ = 0;
      overflow_ = false;
      if (overflow) continue;  // already counted as oversized
      if (len == 0) { bump(stats_.drop_malformed); continue; }  // an empty frame
      on_block(len, visitor);
    }
  }
  LinkStats& stats() { return stats_; }
  const LinkStats& stats() const { return stats_; }
  SeqFilter& seq() { return seq_; }
  const SeqFilter& seq() const { return seq_; }

 private:
  template <class Visitor>
  void on_block(size_t len, Visitor& visitor) {
    size_t n = cobs_decode(enc_, len, dec_, sizeof(dec_));
    if (n == kCobsError || n < kFrameOverhead) { bump(stats_.drop_malformed); return; }
    uint16_t want = uint16_t(dec_[n - 2] | (dec_[n - 1] << 8));
    if (crc16(dec_, n - 2) != want) { bump(stats_.drop_crc); return; }
    uint8_t type = dec_[0];
    uint16_t seq = uint16_t(dec_[1] | (dec_[2] << 8));
    if (sent_by_host(type) != device_side_) { bump(stats_.drop_malformed); return; }
    bool fresh = seq_.fresh(seq);
    Reader r(dec_ + 3, n - kFrameOverhead);
    bool ok = dispatch(MsgType(type), r, [&](const auto& msg) {
      fresh = fresh || restarts_window(msg);
      if (!fresh) return;
      seq_.accept(seq);
      ++stats_.rx_frames;
      visitor(seq, msg);
    });
    if (!ok) { bump(stats_.drop_malformed); return; }
    if (!fresh) bump(stats_.drop_replayed);
  }

  // Only the device restarts its seq from 0 (a new boot), and says so with the RESET fault in
  // its TELEMETRY: the host's window restarts there. The device's window never restarts (a
  // HELLO is a frame like any other, so a replayed one is dropped): a new host numbers its
  // frames from TELEMETRY.last_rx_seq + 1.
  template <class Msg>
  bool restarts_window(const Msg& msg) const {
    if constexpr (std::is_same_v<Msg, Telemetry>) {
      return !device_side_ && (msg.faults & fault::RESET) != 0;
    } else {
      (void)msg;
      return false;
    }
  }

  bool device_side_;
  uint8_t enc_[kMaxEncodedBytes] = {};
  uint8_t dec_[kMaxEncodedBytes] = {};
  size_t len_ = 0;
  bool overflow_ = false;
  LinkStats stats_;
  SeqFilter seq_;
};

// Builds one wire frame (COBS block plus delimiter). Returns its length, 0 if it does not fit.
template <class Msg>
size_t build_frame(const Msg& msg, uint16_t seq, uint8_t* out, size_t cap) {
  uint8_t raw[kMaxFrameBytes];
  Writer w(raw, sizeof(raw));
  w.u8(uint8_t(Msg::kType));
  w.u16(seq);
  encode(msg, w);
  if (!w.ok() || w.size() + 2 > kMaxFrameBytes) return 0;
  size_t n = w.size();
  uint16_t crc = crc16(raw, n);
  raw[n++] = uint8_t(crc);
  raw[n++] = uint8_t(crc >> 8);
  size_t m = cobs_encode(raw, n, out, cap);
  if (m == 0 || m + 1 > cap) return 0;
  out[m] = 0;
  return m + 1;
}

}  // namespace exo::proto
