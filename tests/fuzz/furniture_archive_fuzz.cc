// A Sweet Home 3D furniture archive (.sh3f, a zip): its catalogue, then each of its first models'
// OBJ, materials and textures. The input is read twice: as the bytes it is, and repacked, each
// entry libzip finds written as far as it reads into a fresh archive whose checksums are right.
// The reader refuses an entry whose CRC does not match, and nine in ten mutated archives have one:
// without the repacked copy the catalogue, OBJ and material readers behind it were hardly reached.
#include <zip.h>

#include <algorithm>
#include <list>

#include "pipeline/datagen/furniture.h"
#include "tests/fuzz/fuzz_target.h"

namespace {
namespace fs = std::filesystem;

// `archive` repacked beside it; empty where libzip cannot open it.
fs::path Repack(const fs::path& archive) {
  int error = 0;
  zip_t* in = zip_open(archive.c_str(), ZIP_RDONLY, &error);
  if (!in) return {};
  const fs::path out_path = archive.parent_path() / "repacked.sh3f";
  zip_t* out = zip_open(out_path.c_str(), ZIP_CREATE | ZIP_TRUNCATE, &error);
  if (!out) {
    zip_discard(in);
    return {};
  }
  std::list<std::string> contents;  // zip_close reads them: their addresses must stay
  const zip_int64_t entries = std::min<zip_int64_t>(zip_get_num_entries(in, 0), 64);
  for (zip_int64_t i = 0; i < entries; ++i) {
    const char* name = zip_get_name(in, static_cast<zip_uint64_t>(i), 0);
    zip_stat_t stat;
    if (!name || zip_stat_index(in, static_cast<zip_uint64_t>(i), 0, &stat) != 0 || !(stat.valid & ZIP_STAT_SIZE)) continue;
    zip_file_t* file = zip_fopen_index(in, static_cast<zip_uint64_t>(i), 0);
    if (!file) continue;
    std::string& bytes = contents.emplace_back();
    char chunk[4096];
    zip_int64_t got = 0;
    const zip_uint64_t size = std::min<zip_uint64_t>(stat.size, 1 << 20);  // the declared size, not past it: no CRC check at the end
    while (bytes.size() < size && (got = zip_fread(file, chunk, std::min<zip_uint64_t>(sizeof chunk, size - bytes.size()))) > 0)
      bytes.append(chunk, static_cast<size_t>(got));
    zip_fclose(file);
    zip_source_t* source = zip_source_buffer(out, bytes.data(), bytes.size(), 0);
    if (source && zip_file_add(out, name, source, ZIP_FL_OVERWRITE) < 0) zip_source_free(source);
  }
  const bool written = zip_close(out) == 0;
  if (!written) zip_discard(out);
  zip_discard(in);
  return written ? out_path : fs::path();
}

}  // namespace

SPARSENVS_FUZZ_TARGET(furniture_archive) {
  using namespace sparsenvs;
  auto read = [](const fs::path& archive) {
    fuzz::Parse([&] {
      const auto models = ReadFurnitureCatalogues(archive);
      for (size_t i = 0; i < models.size() && i < 2; ++i) fuzz::Parse([&] { LoadFurnitureModel(models[i]); });
    });
  };
  const fs::path archive = fuzz::WriteInput("catalogue.sh3f", data, size);
  read(archive);
  const fs::path repacked = Repack(archive);
  if (!repacked.empty()) read(repacked);
}
