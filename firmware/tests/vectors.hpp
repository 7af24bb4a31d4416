// Reads firmware/test_vectors.txt (see firmware/vectors.py for the format).
#pragma once
#include <fstream>
#include <sstream>
#include <string>
#include <vector>

namespace exo::test {

struct Vector {
  std::string kind, receiver, name, hex, rest;
};

inline std::vector<Vector> read_vectors(const char* path) {
  std::vector<Vector> out;
  std::ifstream f(path);
  std::string line;
  while (std::getline(f, line)) {
    if (line.empty() || line[0] == '#') continue;
    std::istringstream is(line);
    Vector v;
    is >> v.kind >> v.receiver >> v.name >> v.hex;
    std::getline(is, v.rest);
    if (!v.rest.empty() && v.rest[0] == ' ') v.rest.erase(0, 1);
    out.push_back(v);
  }
  return out;
}

}  // namespace exo::test
