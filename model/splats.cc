// The splats' own arrays (model/splats.h): no LibTorch, so that their file format builds in the
// fuzz harnesses too (tests/fuzz/splat_ply_fuzz.cc).
#include <cmath>
#include <stdexcept>
#include <string>

#include "model/splats.h"

namespace sparsenvs {

void Splats::Resize(size_t n) {
  position.assign(3 * n, 0), log_scale.assign(3 * n, 0), rotation.assign(4 * n, 0), opacity.assign(n, 0);
  sh.assign(3 * kSplatShCoefficients * n, 0);
}

void Splats::CheckShapes() const {
  const size_t n = size();
  auto check = [n](const std::vector<float>& a, size_t width, const char* name) {
    if (a.size() != width * n)
      throw std::invalid_argument(std::string("Splats: ") + name + " holds " + std::to_string(a.size()) + " values, not " +
                                  std::to_string(width) + " x " + std::to_string(n));
  };
  check(position, 3, "position"), check(log_scale, 3, "log_scale"), check(rotation, 4, "rotation");
  check(sh, 3 * kSplatShCoefficients, "sh");
}

bool Splats::AllFinite() const {
  for (const std::vector<float>* a : {&position, &log_scale, &rotation, &opacity, &sh})
    for (float x : *a)
      if (!std::isfinite(x)) return false;
  return true;
}

}  // namespace sparsenvs
