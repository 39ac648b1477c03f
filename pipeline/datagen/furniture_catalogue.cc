// The Sweet Home 3D catalogues: their .properties, the models they list, and a model's mesh.
#include "pipeline/datagen/furniture.h"

#include <assimp/postprocess.h>
#include <assimp/scene.h>
#include <stdlib.h>
#include <zip.h>

#include <algorithm>
#include <assimp/Importer.hpp>
#include <atomic>
#include <cctype>
#include <chrono>
#include <cmath>
#include <fstream>
#include <iomanip>
#include <iostream>
#include <map>
#include <mutex>
#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <random>
#include <set>
#include <sstream>
#include <thread>

#include "io/atomic_file.h"
#include "io/check.h"
#include "io/json_file.h"
#include "pipeline/datagen/furniture_archive.h"

namespace sparsenvs {
namespace fs = std::filesystem;
using Eigen::Vector3f;
using namespace furniture_internal;
namespace {

void AppendUtf8(uint32_t code, std::string* out) {
  if (code < 0x80) {
    out->push_back(static_cast<char>(code));
  } else if (code < 0x800) {
    out->push_back(static_cast<char>(0xC0 | (code >> 6)));
    out->push_back(static_cast<char>(0x80 | (code & 0x3F)));
  } else {
    out->push_back(static_cast<char>(0xE0 | (code >> 12)));
    out->push_back(static_cast<char>(0x80 | ((code >> 6) & 0x3F)));
    out->push_back(static_cast<char>(0x80 | (code & 0x3F)));
  }
}

// A material file whose statements come before its first `newmtl` has nothing for them to set;
// assimp 5.2's MTL reader then writes through a null material (a texture line crashed it: found by
// the furniture_archive fuzzer). Refused here, before the importer sees it.
void CheckMaterialFile(const std::string& text, const std::string& name) {
  std::istringstream lines(text);
  std::string line;
  while (std::getline(lines, line)) {
    const size_t start = line.find_first_not_of(" \t\r");
    if (start == std::string::npos || line[start] == '#') continue;
    if (line.compare(start, 6, "newmtl") == 0) return;
    throw Error(Msg() << name << ": '" << line.substr(start, line.find_first_of(" \t\r", start) - start)
                      << "' before any newmtl: not a material file the OBJ importer can read");
  }
}

}  // namespace

std::vector<std::pair<std::string, std::string>> ParseProperties(const std::string& text) {
  // Logical lines: a line ending in an odd number of backslashes continues on the next one.
  std::vector<std::string> lines;
  std::string current;
  bool continuing = false;
  std::istringstream in(text);
  for (std::string line; std::getline(in, line);) {
    if (!line.empty() && line.back() == '\r') line.pop_back();
    size_t start = 0;
    if (continuing)
      while (start < line.size() && (line[start] == ' ' || line[start] == '\t')) ++start;
    else if (const size_t first = line.find_first_not_of(" \t\f"); first == std::string::npos || line[first] == '#' || line[first] == '!')
      continue;
    size_t backslashes = 0;
    while (backslashes < line.size() - start && line[line.size() - 1 - backslashes] == '\\') ++backslashes;
    continuing = backslashes % 2 == 1;
    current += line.substr(start, line.size() - start - (continuing ? 1 : 0));
    if (!continuing) {
      lines.push_back(current);
      current.clear();
    }
  }
  if (!current.empty()) lines.push_back(current);

  std::vector<std::pair<std::string, std::string>> out;
  for (const std::string& line : lines) {
    std::string key, value;
    std::string* target = &key;
    bool separated = false;
    size_t i = line.find_first_not_of(" \t\f");
    for (; i < line.size(); ++i) {
      const unsigned char c = static_cast<unsigned char>(line[i]);
      if (!separated && (c == '=' || c == ':' || c == ' ' || c == '\t')) {
        separated = true;
        target = &value;
        // Skip the separator and the blanks around it (one '=' or ':' at most).
        size_t j = i;
        while (j + 1 < line.size() && (line[j + 1] == ' ' || line[j + 1] == '\t')) ++j;
        if (c != '=' && c != ':' && j + 1 < line.size() && (line[j + 1] == '=' || line[j + 1] == ':')) ++j;
        while (j + 1 < line.size() && (line[j + 1] == ' ' || line[j + 1] == '\t')) ++j;
        i = j;
        continue;
      }
      if (c == '\\' && i + 1 < line.size()) {
        const char e = line[++i];
        if (e == 'u' && i + 4 < line.size() && std::all_of(line.begin() + static_cast<long>(i) + 1, line.begin() + static_cast<long>(i) + 5, ::isxdigit)) {
          AppendUtf8(static_cast<uint32_t>(std::stoul(line.substr(i + 1, 4), nullptr, 16)), target);
          i += 4;
        } else {
          target->push_back(e == 't' ? '\t' : e == 'n' ? '\n' : e == 'r' ? '\r' : e == 'f' ? '\f' : e);
        }
        continue;
      }
      AppendUtf8(c, target);  // ISO-8859-1: each byte is its code point
    }
    out.emplace_back(key, value);
  }
  return out;
}

bool IsEvaluationModel(const FurnitureModel& model) {
  // The Blend Swap authors of the eight NeRF-synthetic objects (chair, drums, ficus, hotdog, lego,
  // materials, mic, ship), as the NeRF paper credits them.
  static const char* const kAuthors[] = {"1dinc", "bryanajones", "herberhold", "erickfree", "heinzelnisse", "elbrujodelatribu", "up3d.de", "gregzaal"};
  const std::string creator = Lower(model.creator);
  return std::any_of(std::begin(kAuthors), std::end(kAuthors), [&](const char* a) { return creator == a; });
}

std::vector<FurnitureModel> ReadFurnitureCatalogues(const fs::path& dir) {
  std::vector<fs::path> archives;
  if (fs::is_regular_file(dir)) {
    archives.push_back(dir);
  } else if (fs::is_directory(dir)) {
    for (const auto& entry : fs::directory_iterator(dir))
      if (Lower(entry.path().extension().string()) == ".sh3f") archives.push_back(entry.path());
  } else {
    throw Error(Msg() << dir.string() << ": no such furniture folder (Debian: apt install sweethome3d-furniture, or scripts/setup.sh --training)");
  }
  std::sort(archives.begin(), archives.end());
  if (archives.empty()) throw Error(Msg() << dir.string() << ": holds no .sh3f furniture catalogue");
  std::vector<FurnitureModel> models;
  for (const fs::path& archive : archives) {
    std::vector<std::pair<std::string, std::string>> properties;
    try {
      properties = ParseProperties(ZipReader(archive).Read("PluginFurnitureCatalog.properties"));
    } catch (const std::exception& e) {
      throw Error(Msg() << archive.string() << ": not a furniture catalogue (" << e.what() << ")");
    }
    std::map<std::string, std::string> global;
    std::map<int, std::map<std::string, std::string>> per_model;
    for (const auto& [key, value] : properties) {
      const size_t hash = key.rfind('#');
      if (hash == std::string::npos || hash + 1 == key.size() || key.find_first_not_of("0123456789", hash + 1) != std::string::npos) {
        global[key] = value;
        continue;
      }
      per_model[std::stoi(key.substr(hash + 1))][key.substr(0, hash)] = value;
    }
    for (auto& [number, fields] : per_model) {
      if (!fields.count("model")) continue;
      FurnitureModel m;
      m.archive = archive;
      m.catalogue = global.count("name") ? global["name"] : archive.stem().string();
      m.licence = fields.count("license") ? fields["license"] : global["license"];
      m.id = fields.count("id") ? fields["id"] : archive.stem().string() + "#" + std::to_string(number);
      m.name = fields["name"];
      m.creator = fields["creator"];
      m.entry = fields["model"];
      if (!m.entry.empty() && m.entry[0] == '/') m.entry.erase(0, 1);
      if (fields.count("modelRotation")) {
        std::istringstream values(fields["modelRotation"]);
        Eigen::Matrix3f r;
        bool ok = true;
        for (int k = 0; k < 9 && ok; ++k) ok = static_cast<bool>(values >> r(k / 3, k % 3));
        if (ok && r.allFinite()) m.rotation = r;
      }
      models.push_back(m);
    }
  }
  return models;
}

Mesh LoadFurnitureModel(const FurnitureModel& model) {
  TempDir temp;
  const std::string folder = model.entry.substr(0, model.entry.rfind('/') + 1);
  {
    ZipReader zip(model.archive);
    bool found = false;
    for (const std::string& name : zip.Names()) {
      if (name.compare(0, folder.size(), folder) != 0 || name.back() == '/') continue;
      if (name.find("..") != std::string::npos) continue;  // never write outside the temporary folder
      const fs::path path = temp.path() / name;
      fs::create_directories(path.parent_path());
      const std::string bytes = zip.Read(name);
      std::string extension = path.extension().string();
      std::transform(extension.begin(), extension.end(), extension.begin(), [](unsigned char c) { return std::tolower(c); });
      if (extension == ".mtl") CheckMaterialFile(bytes, name);
      std::ofstream(path, std::ios::binary) << bytes;
      found = found || name == model.entry;
    }
    if (!found) throw Error(Msg() << model.entry << ": not in " << model.archive.filename().string());
  }
  const fs::path obj = temp.path() / model.entry;
  Assimp::Importer importer;
  const aiScene* scene = importer.ReadFile(obj.string(), aiProcess_Triangulate | aiProcess_PreTransformVertices | aiProcess_SortByPType |
                                                             aiProcess_JoinIdenticalVertices);
  if (!scene || !scene->mRootNode || (scene->mFlags & AI_SCENE_FLAGS_INCOMPLETE))
    throw Error(Msg() << model.entry << ": the OBJ importer failed (" << importer.GetErrorString() << ")");

  Mesh mesh;
  std::vector<bool> invisible(scene->mNumMaterials, false);
  for (unsigned k = 0; k < scene->mNumMaterials; ++k) {
    const aiMaterial* source = scene->mMaterials[k];
    Material m;
    aiColor3D kd(0.8f, 0.8f, 0.8f);
    source->Get(AI_MATKEY_COLOR_DIFFUSE, kd);
    m.diffuse = Vector3f(kd.r, kd.g, kd.b).cwiseMax(0.f).cwiseMin(1.f);
    float opacity = 1;
    source->Get(AI_MATKEY_OPACITY, opacity);
    invisible[k] = opacity < 0.05f;
    aiString texture_name;
    if (source->GetTexture(aiTextureType_DIFFUSE, 0, &texture_name) == AI_SUCCESS) {
      const fs::path path = FindTexture(obj.parent_path(), texture_name.C_Str());
      if (!path.empty()) m.texture = DecodeTexture(cv::imread(path.string(), cv::IMREAD_UNCHANGED));
    }
    mesh.materials.push_back(m);
  }
  if (mesh.materials.empty()) mesh.materials.push_back(Material());
  for (unsigned k = 0; k < scene->mNumMeshes; ++k) {
    const aiMesh* source = scene->mMeshes[k];
    if (!(source->mPrimitiveTypes & aiPrimitiveType_TRIANGLE)) continue;
    const unsigned material = std::min(source->mMaterialIndex, static_cast<unsigned>(mesh.materials.size() - 1));
    if (material < invisible.size() && invisible[material]) continue;
    const int offset = static_cast<int>(mesh.positions.size());
    Mesh part;
    for (unsigned v = 0; v < source->mNumVertices; ++v) {
      part.positions.emplace_back(source->mVertices[v].x, source->mVertices[v].y, source->mVertices[v].z);
      part.normals.push_back(source->HasNormals() ? Vector3f(source->mNormals[v].x, source->mNormals[v].y, source->mNormals[v].z) : Vector3f::Zero());
      part.uvs.push_back(source->HasTextureCoords(0) ? Eigen::Vector2f(source->mTextureCoords[0][v].x, source->mTextureCoords[0][v].y)
                                                     : Eigen::Vector2f::Zero());
    }
    for (unsigned f = 0; f < source->mNumFaces; ++f) {
      const aiFace& face = source->mFaces[f];
      if (face.mNumIndices != 3) continue;
      mesh.triangles.emplace_back(face.mIndices[0] + offset, face.mIndices[1] + offset, face.mIndices[2] + offset);
      mesh.triangle_material.push_back(static_cast<int>(material));
    }
    mesh.positions.insert(mesh.positions.end(), part.positions.begin(), part.positions.end());
    mesh.normals.insert(mesh.normals.end(), part.normals.begin(), part.normals.end());
    mesh.uvs.insert(mesh.uvs.end(), part.uvs.begin(), part.uvs.end());
  }
  if (mesh.triangles.empty()) throw Error(Msg() << model.entry << ": no triangles");
  try {
    mesh.Check();
    mesh.Transform(Eigen::Affine3f(model.rotation));
    if (!(mesh.Bounds().sizes().maxCoeff() > 0)) throw Error("the model has no extent");
  } catch (const Error& e) {
    throw Error(Msg() << model.entry << ": " << e.what());
  }
  return mesh;
}

}  // namespace sparsenvs
