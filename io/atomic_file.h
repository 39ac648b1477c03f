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

// A staging directory beside `target` (MakeStagingDirectory) that removes itself, with whatever was
// written into it, unless it was moved into place: whatever throws before Commit, the workspace
// keeps no half-written folder.
class StagedDirectory {
 public:
  explicit StagedDirectory(const std::filesystem::path& target);
  ~StagedDirectory();
  StagedDirectory(const StagedDirectory&) = delete;
  StagedDirectory& operator=(const StagedDirectory&) = delete;

  const std::filesystem::path& path() const { return path_; }
  std::filesystem::path operator/(const std::filesystem::path& name) const { return path_ / name; }
  // Replaces the target by the staged directory (ReplaceDirectory); CommitTo puts it at `other`.
  void Commit() { CommitTo(target_); }
  void CommitTo(const std::filesystem::path& other);

 private:
  std::filesystem::path path_, target_;
  bool committed_ = false;
};

}  // namespace sparsenvs
