// A tiny test harness: TEST(name) { CHECK(cond); CHECK_NEAR(a, b, tol); } and RUN_TESTS().
#pragma once
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <functional>
#include <string>
#include <vector>

namespace check {
struct Case { const char* name; std::function<void()> fn; };
inline std::vector<Case>& cases() { static std::vector<Case> c; return c; }
inline int& failures() { static int f = 0; return f; }
struct Reg { Reg(const char* n, std::function<void()> f) { cases().push_back({n, std::move(f)}); } };
inline int run_all() {
  for (auto& c : cases()) {
    int before = failures();
    c.fn();
    std::printf("%s %s\n", failures() == before ? "ok  " : "FAIL", c.name);
  }
  std::printf("%zu tests, %d failed checks\n", cases().size(), failures());
  return failures() ? 1 : 0;
}
}  // namespace check

#define TEST(name) \
  static void name(); \
  static check::Reg reg_##name(#name, name); \
  static void name()
#define CHECK(cond) \
  do { if (!(cond)) { ++check::failures(); std::printf("  %s:%d: CHECK(%s)\n", __FILE__, __LINE__, #cond); } } while (0)
#define CHECK_NEAR(a, b, tol) \
  do { double a_ = (a), b_ = (b); if (!(std::fabs(a_ - b_) <= (tol))) { ++check::failures(); \
    std::printf("  %s:%d: %s = %.9g, %s = %.9g, tolerance %g\n", __FILE__, __LINE__, #a, a_, #b, b_, double(tol)); } } while (0)
#define RUN_TESTS() int main() { return check::run_all(); }
