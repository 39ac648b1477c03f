#pragma once
// One fuzz target per parser, written once and built two ways:
//   SPARSENVS_FUZZ_TARGET(npy) { ... parse data[0, size) ... }
// With -DSPARSENVS_FUZZ=ON (clang) each harness file is a libFuzzer binary (scripts/fuzz.sh runs
// them); in the ordinary build the same bodies are registered by name for corpus_replay_test.cc,
// which runs every file of tests/fuzz/corpus/<name>/ through them, in the GCC build and under the
// sanitizers. A body lets only the project's own Error through as the refusal of bad input (Parse);
// anything else that escapes, a sanitizer report, or a crash is a finding.
#include <cstddef>
#include <cstdint>
#include <filesystem>
#include <map>
#include <string>

#include "io/check.h"

namespace sparsenvs::fuzz {

using Target = void (*)(const uint8_t* data, size_t size);
// The registered targets by name (the ordinary build).
std::map<std::string, Target>& Targets();
struct Registration {
  Registration(const char* name, Target target) { Targets()[name] = target; }
};

// Runs `parse`: an Error is bad input refused as it should be; anything else propagates.
template <typename F>
void Parse(F&& parse) {
  try {
    parse();
  } catch (const Error&) {
  }
}

// Writes the input to `name` in this process's scratch folder (cleared of other files first) and
// returns its path: for the parsers that read files.
std::filesystem::path WriteInput(const std::string& name, const uint8_t* data, size_t size);
// The scratch folder itself, emptied.
std::filesystem::path FreshScratch();

}  // namespace sparsenvs::fuzz

#ifdef SPARSENVS_FUZZING
#define SPARSENVS_FUZZ_TARGET(name)                                                       \
  static void FuzzBody_##name(const uint8_t* data, size_t size);                           \
  extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {                \
    FuzzBody_##name(data, size);                                                           \
    return 0;                                                                              \
  }                                                                                        \
  static void FuzzBody_##name(const uint8_t* data, size_t size)
#else
#define SPARSENVS_FUZZ_TARGET(name)                                                               \
  static void FuzzBody_##name(const uint8_t* data, size_t size);                                   \
  static const ::sparsenvs::fuzz::Registration kFuzzRegistration_##name(#name, FuzzBody_##name); \
  static void FuzzBody_##name(const uint8_t* data, size_t size)
#endif
