#pragma once
// What the furniture catalogue reader and the scene renderer share (pipeline/datagen/furniture*.cc):
// zip archives, a scratch folder, texture decoding and lookup. Internal to the datagen library.
#include <stdlib.h>
#include <zip.h>

#include <filesystem>
#include <opencv2/core.hpp>
#include <string>
#include <vector>

#include "io/check.h"

namespace sparsenvs::furniture_internal {
namespace fs = std::filesystem;

constexpr int kMaxTextureSize = 1024;  // larger textures are shrunk on load (the views are 400 px)

class ZipReader {
 public:
  explicit ZipReader(const fs::path& path) : path_(path) {
    int error = 0;
    zip_ = zip_open(path.c_str(), ZIP_RDONLY, &error);
    if (!zip_) {
      zip_error_t e;
      zip_error_init_with_code(&e, error);
      const std::string what = zip_error_strerror(&e);
      zip_error_fini(&e);
      throw Error(Msg() << path.string() << ": cannot open as a zip archive (" << what << ")");
    }
  }
  ~ZipReader() { zip_discard(zip_); }
  ZipReader(const ZipReader&) = delete;
  ZipReader& operator=(const ZipReader&) = delete;

  std::vector<std::string> Names() const {
    std::vector<std::string> names;
    const zip_int64_t n = zip_get_num_entries(zip_, 0);
    for (zip_int64_t i = 0; i < n; ++i)
      if (const char* name = zip_get_name(zip_, static_cast<zip_uint64_t>(i), 0)) names.emplace_back(name);
    return names;
  }

  std::string Read(const std::string& name) const {
    const zip_int64_t index = zip_name_locate(zip_, name.c_str(), 0);
    if (index < 0) throw Error(Msg() << path_.string() << ": no entry " << name);
    zip_stat_t stat;
    if (zip_stat_index(zip_, static_cast<zip_uint64_t>(index), 0, &stat) != 0 || !(stat.valid & ZIP_STAT_SIZE))
      throw Error(Msg() << path_.string() << ": cannot read the size of " << name);
    if (stat.size > (1ull << 30)) throw Error(Msg() << path_.string() << ": " << name << " is larger than 1 GiB");
    zip_file_t* file = zip_fopen_index(zip_, static_cast<zip_uint64_t>(index), 0);
    if (!file) throw Error(Msg() << path_.string() << ": cannot open " << name);
    // Grown as the bytes arrive, not sized by the header: a header claiming a gigabyte in a
    // kilobyte's archive cost a gigabyte of zeroes and seconds before the read came up short.
    std::string bytes;
    char chunk[1 << 16];
    zip_int64_t got;
    while ((got = zip_fread(file, chunk, sizeof chunk)) > 0 && bytes.size() + static_cast<zip_uint64_t>(got) <= stat.size)
      bytes.append(chunk, static_cast<size_t>(got));
    zip_fclose(file);
    if (got != 0 || bytes.size() != stat.size)
      throw Error(Msg() << path_.string() << ": " << name << " holds other than the " << stat.size << " bytes its header gives");
    return bytes;
  }

 private:
  fs::path path_;
  zip_t* zip_ = nullptr;
};

// A fresh folder under the system's temporary directory, removed with the object.
class TempDir {
 public:
  TempDir() {
    std::string pattern = (fs::temp_directory_path() / "sparsenvs-mesh-XXXXXX").string();
    if (!mkdtemp(pattern.data())) throw Error("cannot create a temporary folder for a model");
    path_ = pattern;
  }
  ~TempDir() {
    std::error_code ec;
    fs::remove_all(path_, ec);
  }
  TempDir(const TempDir&) = delete;
  TempDir& operator=(const TempDir&) = delete;
  const fs::path& path() const { return path_; }

 private:
  fs::path path_;
};

std::string Lower(std::string s);
bool IsImageName(const std::string& name);
// An image as CV_32FC3 RGB in [0, 1], at most kMaxTextureSize on its longer side; empty if undecodable.
cv::Mat DecodeTexture(const cv::Mat& decoded);
// The texture file a material names, found next to the OBJ: exactly, with '\\' as '/', or by its
// file name in any case.
std::filesystem::path FindTexture(const std::filesystem::path& folder, std::string name);

}  // namespace sparsenvs::furniture_internal
