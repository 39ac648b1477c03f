#pragma once
// Whole-file reads and crash-safe writes. A write goes to a temporary file beside the target, is
// flushed to disk and then renamed over it, so a reader sees the old file or the new one, never half.
#include <filesystem>
#include <string>

namespace sparsenvs {

// Throws sparsenvs::Error naming the path when it cannot be read.
std::string ReadFile(const std::filesystem::path& path);
void WriteFileAtomic(const std::filesystem::path& path, const std::string& bytes);
// Replaces the directory `target` by `staged` (a fully written sibling directory) with renames only;
// the old contents are removed after the new ones are in place.
void ReplaceDirectory(const std::filesystem::path& staged, const std::filesystem::path& target);
// A fresh, empty directory next to `target`, on the same file system so that rename works.
std::filesystem::path MakeStagingDirectory(const std::filesystem::path& target);

}  // namespace sparsenvs
