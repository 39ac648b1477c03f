// Every committed fuzz corpus file through its harness (tests/fuzz/*_fuzz.cc), as libFuzzer runs it:
// the project's own Error is the only exception a parser may let out. The corpus holds valid files
// the project and the tools it reads from write, and the input of every bug the fuzzers found
// (docs/testing.md, "Fuzzing"); under scripts/test.sh's sanitizer pass a memory error or undefined
// behaviour in a parser fails here too.
#include <gtest/gtest.h>

#include <filesystem>
#include <string>
#include <typeinfo>

#include "io/atomic_file.h"
#include "io/check.h"
#include "tests/fuzz/fuzz_target.h"

namespace sparsenvs {
namespace {
namespace fs = std::filesystem;

const fs::path kCorpus = fs::path(SPARSENVS_SOURCE_DIR) / "tests/fuzz/corpus";

TEST(CorpusReplayTest, EveryCorpusFileGoesThroughItsParserLettingOutOnlyTheProjectsErrors) {
  ASSERT_GE(fuzz::Targets().size(), 10u);
  for (const auto& [name, target] : fuzz::Targets()) {
    const fs::path dir = kCorpus / name;
    ASSERT_TRUE(fs::is_directory(dir)) << name << ": no corpus folder " << dir;
    int files = 0;
    for (const auto& entry : fs::directory_iterator(dir)) {
      const std::string bytes = ReadFile(entry.path());
      try {
        target(reinterpret_cast<const uint8_t*>(bytes.data()), bytes.size());
      } catch (const std::exception& e) {
        ADD_FAILURE() << entry.path().string() << ": " << typeid(e).name() << " escaped: " << e.what();
      } catch (...) {
        ADD_FAILURE() << entry.path().string() << ": a non-standard exception escaped";
      }
      ++files;
    }
    EXPECT_GE(files, 1) << name;
  }
  for (const auto& entry : fs::directory_iterator(kCorpus))
    EXPECT_TRUE(fuzz::Targets().count(entry.path().filename().string())) << entry.path() << ": a corpus without a harness";
}

// The rule the harnesses apply: a refusal (Error) is the expected outcome, anything else is not.
TEST(CorpusReplayTest, OnlyTheProjectsErrorCountsAsARefusal) {
  EXPECT_NO_THROW(fuzz::Parse([] { throw Error("bad input"); }));
  EXPECT_THROW(fuzz::Parse([] { throw std::out_of_range("a foreign exception"); }), std::out_of_range);
}

}  // namespace
}  // namespace sparsenvs
