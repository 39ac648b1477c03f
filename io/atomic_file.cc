#include "io/atomic_file.h"

#include <fcntl.h>
#include <unistd.h>

#include <atomic>
#include <cerrno>
#include <cstring>
#include <fstream>
#include <sstream>

#include "io/check.h"

namespace sparsenvs {
namespace fs = std::filesystem;
namespace {

std::string UniqueSuffix() {
  static std::atomic<int> counter{0};
  return ".tmp-" + std::to_string(::getpid()) + "-" + std::to_string(counter++);
}

}  // namespace

std::string ReadFile(const fs::path& path) {
  std::error_code ec;
  if (fs::is_directory(path, ec)) throw Error(Msg() << path.string() << ": is a directory, expected a file");
  std::ifstream in(path, std::ios::binary);
  if (!in) throw Error(Msg() << path.string() << ": cannot open for reading (" << std::strerror(errno) << ")");
  std::ostringstream buffer;
  buffer << in.rdbuf();
  if (in.bad()) throw Error(Msg() << path.string() << ": read error");
  return buffer.str();
}

void WriteFileAtomic(const fs::path& path, const std::string& bytes) {
  if (path.has_parent_path()) fs::create_directories(path.parent_path());
  const fs::path temp = path.string() + UniqueSuffix();
  const int fd = ::open(temp.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
  if (fd < 0) throw Error(Msg() << temp.string() << ": cannot create (" << std::strerror(errno) << ")");
  size_t written = 0;
  while (written < bytes.size()) {
    const ssize_t n = ::write(fd, bytes.data() + written, bytes.size() - written);
    if (n < 0 && errno == EINTR) continue;
    if (n <= 0) {
      const int err = errno;
      ::close(fd);
      ::unlink(temp.c_str());
      throw Error(Msg() << path.string() << ": write failed (" << std::strerror(err) << ")");
    }
    written += static_cast<size_t>(n);
  }
  if (::fsync(fd) != 0 || ::close(fd) != 0) {
    ::unlink(temp.c_str());
    throw Error(Msg() << path.string() << ": could not flush to disk");
  }
  if (::rename(temp.c_str(), path.c_str()) != 0) {
    const int err = errno;
    ::unlink(temp.c_str());
    throw Error(Msg() << path.string() << ": rename failed (" << std::strerror(err) << ")");
  }
}

fs::path MakeStagingDirectory(const fs::path& target) {
  const fs::path staged = target.string() + UniqueSuffix();
  fs::create_directories(staged);
  return staged;
}

StagedDirectory::StagedDirectory(const fs::path& target) : path_(MakeStagingDirectory(target)), target_(target) {}

StagedDirectory::~StagedDirectory() {
  std::error_code ignored;
  if (!committed_) fs::remove_all(path_, ignored);
}

void StagedDirectory::CommitTo(const fs::path& other) {
  SNV_CHECK(!committed_);
  ReplaceDirectory(path_, other);
  committed_ = true;
}

void ReplaceDirectory(const fs::path& staged, const fs::path& target) {
  const fs::path old = target.string() + ".old" + UniqueSuffix();
  std::error_code ec;
  const bool had_target = fs::exists(target, ec);
  if (had_target) fs::rename(target, old);
  fs::rename(staged, target);
  if (had_target) fs::remove_all(old, ec);
}

}  // namespace sparsenvs
