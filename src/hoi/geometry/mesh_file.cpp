// Mesh files through assimp (Debian's libassimp-dev): the library parses, triangulates and joins
// vertices; this file merges the meshes, drops what has no area and turns failures into messages.
// A .ply file's header and length are checked first: assimp 5.2 loops forever on a header cut
// short, aborts on a vertex list cut short and repeats the last face in place of missing ones.
#include "hoi/geometry/mesh_file.h"

#include <algorithm>
#include <array>
#include <cctype>
#include <cmath>
#include <filesystem>

#include "hoi/core/error.h"
#include "hoi/core/files.h"

#if HOIGPT_HAVE_ASSIMP
#include <cstring>
#include <sstream>
#include <vector>

#include <assimp/Importer.hpp>
#include <assimp/postprocess.h>
#include <assimp/scene.h>
#endif

namespace hoi::geometry {

#if HOIGPT_HAVE_ASSIMP

namespace {

// Bytes of a PLY scalar type; 0 for an unknown name.
size_t ply_type_size(const std::string& t) {
  if (t == "char" || t == "uchar" || t == "int8" || t == "uint8") return 1;
  if (t == "short" || t == "ushort" || t == "int16" || t == "uint16") return 2;
  if (t == "int" || t == "uint" || t == "int32" || t == "uint32" || t == "float" || t == "float32") return 4;
  if (t == "double" || t == "float64") return 8;
  return 0;
}

struct PlyProperty {
  size_t size = 0;        // the value's bytes
  size_t count_size = 0;  // a list's count bytes; 0 for a scalar
};
struct PlyElement {
  std::string name;
  uint64_t count = 0;
  std::vector<PlyProperty> properties;
};

// Checks that a .ply file's header is complete and its data holds every element the header
// declares (walking the values without keeping them), so that assimp only sees whole files.
void check_ply(const std::string& path, const std::string& bytes) {
  const auto fail = [&](const std::string& what) {
    throw Error("cannot read mesh file '" + path + "': " + what +
                "; the file is truncated or damaged, export it again");
  };
  const size_t end = bytes.find("end_header");
  if (end == std::string::npos) fail("its PLY header has no end_header line");
  size_t body = bytes.find('\n', end);
  if (body == std::string::npos) fail("its PLY header has no end_header line");
  ++body;
  std::istringstream header(bytes.substr(0, end));
  std::string line, format;
  std::vector<PlyElement> elements;
  while (std::getline(header, line)) {
    std::istringstream w(line);
    std::string key;
    w >> key;
    if (key == "format") {
      w >> format;
    } else if (key == "element") {
      PlyElement e;
      if (!(w >> e.name >> e.count)) fail("header line '" + line + "' is not 'element NAME COUNT'");
      elements.push_back(e);
    } else if (key == "property") {
      if (elements.empty()) fail("a property comes before any element");
      std::string type, count_type, value_type;
      w >> type;
      PlyProperty p;
      if (type == "list") {
        w >> count_type >> value_type;
        p.count_size = ply_type_size(count_type);
        p.size = ply_type_size(value_type);
        if (!p.count_size) fail("unknown list count type '" + count_type + "'");
      } else {
        p.size = ply_type_size(type);
      }
      if (!p.size) fail("header line '" + line + "' names an unknown type");
      elements.back().properties.push_back(p);
    }
  }
  const bool ascii = format == "ascii", little = format == "binary_little_endian";
  if (!ascii && !little && format != "binary_big_endian")
    fail("format '" + format + "' is not ascii, binary_little_endian or binary_big_endian");
  const auto truncated = [&](const PlyElement& e, uint64_t i) {
    fail("the header declares " + std::to_string(e.count) + " " + e.name + " elements but the data ends at number " +
         std::to_string(i + 1));
  };
  const auto check_count = [&](const PlyElement& e, uint64_t i, uint64_t n) {
    if (n == 0 && e.name == "face") fail(e.name + " " + std::to_string(i + 1) + " has no vertices");
  };
  if (ascii) {
    std::istringstream data(bytes.substr(body));
    std::string token;
    for (const auto& e : elements)
      for (uint64_t i = 0; i < e.count; ++i)
        for (const auto& p : e.properties) {
          if (!(data >> token)) truncated(e, i);
          if (!p.count_size) continue;
          char* stop = nullptr;
          const unsigned long long n = std::strtoull(token.c_str(), &stop, 10);
          if (!stop || *stop) fail("a list count '" + token + "' in " + e.name + " " + std::to_string(i + 1) +
                                   " is not a whole number");
          check_count(e, i, n);
          for (unsigned long long k = 0; k < n; ++k)
            if (!(data >> token)) truncated(e, i);
        }
    return;
  }
  size_t at = body;
  for (const auto& e : elements)
    for (uint64_t i = 0; i < e.count; ++i)
      for (const auto& p : e.properties) {
        uint64_t n = 1;
        if (p.count_size) {
          if (bytes.size() - at < p.count_size) truncated(e, i);
          unsigned char c[8] = {0};
          std::memcpy(c, bytes.data() + at, p.count_size);
          n = 0;
          for (size_t b = 0; b < p.count_size; ++b) n |= uint64_t{c[little ? b : p.count_size - 1 - b]} << (8 * b);
          at += p.count_size;
          check_count(e, i, n);
        }
        if ((bytes.size() - at) / p.size < n) truncated(e, i);
        at += n * p.size;
      }
}

}  // namespace

bool mesh_files_supported() { return true; }

MeshFile read_mesh_file(const std::string& path, const MeshFileOptions& options) {
  check(std::isfinite(options.scale) && options.scale > 0,
        "mesh file '" + path + "': scale " + std::to_string(options.scale) + " must be a finite number > 0");
  std::error_code ec;
  check(std::filesystem::is_regular_file(path, ec),
        "mesh file '" + path + "' does not exist (or is not a file); check the path");
  std::string ext = std::filesystem::path(path).extension().string();
  for (auto& c : ext) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  if (ext == ".ply") check_ply(path, read_file(path));
  Assimp::Importer importer;
  // Normals and texture coordinates are not needed: dropping them lets vertices join by position.
  importer.SetPropertyInteger(AI_CONFIG_PP_RVC_FLAGS, aiComponent_NORMALS | aiComponent_TEXCOORDS |
                                                          aiComponent_COLORS | aiComponent_TANGENTS_AND_BITANGENTS);
  const aiScene* scene = importer.ReadFile(
      path, aiProcess_RemoveComponent | aiProcess_Triangulate | aiProcess_JoinIdenticalVertices |
                aiProcess_PreTransformVertices | aiProcess_ValidateDataStructure);
  if (!scene || (scene->mFlags & AI_SCENE_FLAGS_INCOMPLETE))
    throw Error("cannot read mesh file '" + path + "': " + importer.GetErrorString() +
                "; give a Wavefront .obj or a .ply (ASCII or binary) file, and export it again if it is "
                "truncated or damaged");
  MeshFile out;
  for (unsigned m = 0; m < scene->mNumMeshes; ++m) {
    const aiMesh* mesh = scene->mMeshes[m];
    const auto base = static_cast<int32_t>(out.mesh.vertices.size());
    for (unsigned v = 0; v < mesh->mNumVertices; ++v) {
      const aiVector3D& p = mesh->mVertices[v];
      out.mesh.vertices.push_back(Vec3f{p.x, p.y, p.z} * options.scale);
    }
    for (unsigned f = 0; f < mesh->mNumFaces; ++f) {
      const aiFace& face = mesh->mFaces[f];
      if (face.mNumIndices != 3) {
        ++out.skipped_primitives;
        continue;
      }
      const std::array<int32_t, 3> t{base + static_cast<int32_t>(face.mIndices[0]),
                                     base + static_cast<int32_t>(face.mIndices[1]),
                                     base + static_cast<int32_t>(face.mIndices[2])};
      const Vec3f &a = out.mesh.vertices[t[0]], &b = out.mesh.vertices[t[1]], &c = out.mesh.vertices[t[2]];
      const float twice_area = norm(cross(b - a, c - a));
      const float longest = std::max({norm(b - a), norm(c - b), norm(a - c)});
      if (t[0] == t[1] || t[1] == t[2] || t[2] == t[0] || !(twice_area > 1e-12f * longest * longest)) {
        ++out.degenerate_faces;
        continue;
      }
      out.mesh.faces.push_back(t);
    }
  }
  check(!out.mesh.faces.empty(), "mesh file '" + path + "' holds no triangles (" +
                                     std::to_string(out.skipped_primitives) + " points or lines, " +
                                     std::to_string(out.degenerate_faces) +
                                     " faces without area); export the object's surface as polygons");
  validate(out.mesh, "mesh file '" + path + "'");
  return out;
}

#else

bool mesh_files_supported() { return false; }

MeshFile read_mesh_file(const std::string& path, const MeshFileOptions&) {
  throw Error("cannot read mesh file '" + path +
              "': this hoigpt was built without a mesh reader; install libassimp-dev (scripts/setup.sh "
              "does), then configure and build again (cmake -S . -B build && cmake --build build)");
}

#endif

}  // namespace hoi::geometry
