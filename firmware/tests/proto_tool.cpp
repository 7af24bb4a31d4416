// exo_proto_tool: the C++ side for the Python tests.
//   decode device|host HEX  -> one canonical text line per accepted frame, then the counters
//   butter ORDER CUTOFF_HZ SAMPLE_HZ N -> "sos b0 b1 b2 1 a1 a2" lines, then N impulse samples
#include <cstdio>
#include <cstdlib>
#include <string>

#include "control.hpp"
#include "text.hpp"

int main(int argc, char** argv) {
  std::string cmd = argc > 1 ? argv[1] : "";
  if (cmd == "decode" && argc == 4) {
    auto d = exo::test::decode_stream(exo::test::from_hex(argv[3]), std::string(argv[2]) == "device");
    for (auto& t : d.texts) std::printf("%s\n", t.c_str());
    std::printf("rx=%u crc=%u malformed=%u oversized=%u replayed=%u\n", unsigned(d.stats.rx_frames),
                unsigned(d.stats.drop_crc), unsigned(d.stats.drop_malformed), unsigned(d.stats.drop_oversized),
                unsigned(d.stats.drop_replayed));
    return 0;
  }
  if (cmd == "butter" && argc == 6) {
    exo::Butterworth f;
    if (!f.design(std::atoi(argv[2]), std::atof(argv[3]), std::atof(argv[4]))) {
      std::fprintf(stderr, "exo_proto_tool: invalid filter\n");
      return 2;
    }
    for (int i = 0; i < f.sections(); ++i) {
      const auto& q = f.section(i);
      std::printf("sos %.17g %.17g %.17g 1 %.17g %.17g\n", q.b0, q.b1, q.b2, q.a1, q.a2);
    }
    int n = std::atoi(argv[5]);
    for (int i = 0; i < n; ++i) std::printf("%.17g\n", f.step(i == 0 ? 1.0 : 0.0));
    return 0;
  }
  std::fprintf(stderr, "usage: exo_proto_tool decode device|host HEX | butter ORDER FC FS N\n");
  return 2;
}
