#pragma once
// Content digests for the manifest: they tell a stage whether its inputs changed since it last ran.
// FNV-1a (64 bit) is enough for change detection; it is not meant to resist deliberate collisions.
#include <cstdint>
#include <filesystem>
#include <string>
#include <vector>

namespace sparsenvs {

std::string DigestBytes(const std::string& bytes);               // 16 hex digits
std::string DigestFile(const std::filesystem::path& path);       // of the file's bytes
// Of every regular file below `dir`, in sorted relative-path order, names included.
std::string DigestDirectory(const std::filesystem::path& dir);

}  // namespace sparsenvs
