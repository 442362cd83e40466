// Mesh files. Wavefront .obj and .ply (ASCII, and binary in either byte order) are read here,
// with no library: every byte is checked, so a truncated or damaged file is an error that names
// the file and the line or element. Other formats go through assimp (Debian's libassimp-dev)
// when the build has it. Either way polygons are triangulated, identical positions joined,
// vertices no face uses dropped and faces without area counted and dropped.
#include "hoi/geometry/mesh_file.h"

#include <algorithm>
#include <array>
#include <cctype>
#include <charconv>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <string_view>
#include <unordered_map>
#include <vector>

#include "hoi/core/error.h"
#include "hoi/core/files.h"

#if HOIGPT_HAVE_ASSIMP
#include <assimp/postprocess.h>
#include <assimp/scene.h>
#include <assimp/Importer.hpp>
#endif

namespace hoi::geometry {

namespace {

// What a reader hands on: positions in the file's order and polygons over them.
struct Polygons {
  std::vector<Vec3f> positions;
  std::vector<int64_t> corners;  // the polygons' 0-based position indices, back to back
  std::vector<size_t> ends;      // where each polygon's corners end
  int64_t skipped_primitives = 0;
};

bool is_space(char c) { return c == ' ' || c == '\t' || c == '\r' || c == '\v' || c == '\f'; }

// The whole of `s` as a number (double or int64_t), a leading '+' allowed.
template <typename T>
bool parse(std::string_view s, T& out) {
  if (!s.empty() && s.front() == '+') s.remove_prefix(1);
  const auto [end, ec] = std::from_chars(s.data(), s.data() + s.size(), out);
  return ec == std::errc() && end == s.data() + s.size() && !s.empty();
}

// The words of `line` between runs of characters for which separates(c) holds.
template <typename Separates>
void split_words(std::string_view line, Separates separates, std::vector<std::string_view>& words) {
  words.clear();
  for (size_t i = 0; i < line.size();) {
    while (i < line.size() && separates(line[i])) ++i;
    size_t j = i;
    while (j < line.size() && !separates(line[j])) ++j;
    if (j > i) words.push_back(line.substr(i, j - i));
    i = j;
  }
}

// The triangles of one polygon, in its winding: a fan from its first corner when it is convex,
// ear clipping in its plane otherwise (a fan again past 64 corners, where clipping
// would take seconds over a file of such polygons, or where no ear is found).
void triangulate(const std::vector<Vec3f>& p, const int64_t* c, size_t n, std::vector<std::array<int64_t, 3>>& out) {
  const auto fan = [&](const std::vector<size_t>& ring) {
    for (size_t i = 1; i + 1 < ring.size(); ++i) out.push_back({c[ring[0]], c[ring[i]], c[ring[i + 1]]});
  };
  std::vector<size_t> ring(n);
  for (size_t i = 0; i < n; ++i) ring[i] = i;
  if (n == 3) return fan(ring);
  Vec3f normal{0, 0, 0};  // Newell's normal
  for (size_t i = 0; i < n; ++i) {
    const Vec3f &a = p[c[i]], &b = p[c[(i + 1) % n]];
    normal = normal + Vec3f{(a.y - b.y) * (a.z + b.z), (a.z - b.z) * (a.x + b.x), (a.x - b.x) * (a.y + b.y)};
  }
  bool convex = true;
  for (size_t i = 0; i < n && convex; ++i) {
    const Vec3f &a = p[c[(i + n - 1) % n]], &b = p[c[i]], &d = p[c[(i + 1) % n]];
    convex = dot(cross(b - a, d - b), normal) >= 0;
  }
  if (convex || n > 64 || !(norm(normal) > 0)) return fan(ring);
  // Project onto the plane that drops the normal's largest axis, counter-clockwise about it.
  const int axis = std::fabs(normal.x) >= std::fabs(normal.y) && std::fabs(normal.x) >= std::fabs(normal.z) ? 0
                   : std::fabs(normal.y) >= std::fabs(normal.z)                                             ? 1
                                                                                                            : 2;
  const int u = (axis + 1) % 3, v = (axis + 2) % 3;
  const float sign = normal[axis] >= 0 ? 1.f : -1.f;
  const auto cross2 = [&](size_t a, size_t b, size_t d) {
    const Vec3f &A = p[c[a]], &B = p[c[b]], &D = p[c[d]];
    return sign * ((B[u] - A[u]) * (D[v] - A[v]) - (B[v] - A[v]) * (D[u] - A[u]));
  };
  while (ring.size() > 3) {
    bool clipped = false;
    for (size_t i = 0; i < ring.size() && !clipped; ++i) {
      const size_t a = ring[(i + ring.size() - 1) % ring.size()], b = ring[i], d = ring[(i + 1) % ring.size()];
      if (!(cross2(a, b, d) > 0)) continue;  // a reflex or straight corner is no ear
      bool empty = true;
      for (size_t k : ring)
        if (k != a && k != b && k != d && cross2(a, b, k) >= 0 && cross2(b, d, k) >= 0 && cross2(d, a, k) >= 0) {
          empty = false;
          break;
        }
      if (!empty) continue;
      out.push_back({c[a], c[b], c[d]});
      ring.erase(ring.begin() + static_cast<std::ptrdiff_t>(i));
      clipped = true;
    }
    if (!clipped) return fan(ring);
  }
  fan(ring);
}

// Triangulates, joins identical positions (numbered in the order faces first use them, as assimp
// numbers them), drops unused positions and faces without area.
MeshFile assemble(const Polygons& in, const std::string& path) {
  MeshFile out;
  out.skipped_primitives = in.skipped_primitives;
  const auto count = static_cast<int64_t>(in.positions.size());
  std::vector<std::array<int64_t, 3>> triangles;
  size_t begin = 0;
  for (size_t f = 0; f < in.ends.size(); ++f) {
    for (size_t k = begin; k < in.ends[f]; ++k)
      check(in.corners[k] >= 0 && in.corners[k] < count,
            "cannot read mesh file '" + path + "': face " + std::to_string(f + 1) + " uses vertex " +
                std::to_string(in.corners[k] + 1) + " of " + std::to_string(count) +
                "; the file is truncated or damaged, export it again");
    triangulate(in.positions, in.corners.data() + begin, in.ends[f] - begin, triangles);
    begin = in.ends[f];
  }
  // Positions join by their bits, -0 as +0: exactly the positions that compare equal.
  using Key = std::array<uint32_t, 3>;
  struct KeyHash {
    size_t operator()(const Key& k) const {
      return (uint64_t{k[0]} * 0x9E3779B97F4A7C15ull) ^ (uint64_t{k[1]} * 0xC2B2AE3D27D4EB4Full) ^ k[2];
    }
  };
  std::unordered_map<Key, int32_t, KeyHash> joined;
  std::vector<int32_t> renumbered(in.positions.size(), -1);
  const auto vertex = [&](int64_t i) {
    if (renumbered[i] >= 0) return renumbered[i];
    const Vec3f& v = in.positions[i];
    Key key;
    for (int c = 0; c < 3; ++c) {
      const float x = v[c] == 0 ? 0.f : v[c];
      std::memcpy(&key[c], &x, sizeof x);
    }
    const auto [at, added] = joined.try_emplace(key, static_cast<int32_t>(out.mesh.vertices.size()));
    if (added) {
      check(out.mesh.vertices.size() < static_cast<size_t>(INT32_MAX),
            "mesh file '" + path + "' has more vertices than a mesh holds (2^31)");
      out.mesh.vertices.push_back(v);
    }
    return renumbered[i] = at->second;
  };
  const auto same = [](const Vec3f& a, const Vec3f& b) { return a.x == b.x && a.y == b.y && a.z == b.z; };
  for (const auto& t : triangles) {
    const Vec3f &a = in.positions[t[0]], &b = in.positions[t[1]], &c = in.positions[t[2]];
    const float twice_area = norm(cross(b - a, c - a));
    const float longest = std::max({norm(b - a), norm(c - b), norm(a - c)});
    // Checked before the corners are numbered, so that vertices only dropped faces use are dropped.
    if (same(a, b) || same(b, c) || same(c, a) || !(twice_area > 1e-12f * longest * longest)) {
      ++out.degenerate_faces;
      continue;
    }
    out.mesh.faces.push_back({vertex(t[0]), vertex(t[1]), vertex(t[2])});
  }
  return out;
}

// ---- Wavefront .obj ------------------------------------------------------------------------
// v x y z [w | r g b], f / l / p with v, v/vt, v//vn or v/vt/vn corners (negative: counted back
// from the last vertex so far), a trailing backslash continuing a line, # comments. Every other
// statement (vt, vn, o, g, s, usemtl, mtllib, ...) is skipped.
Polygons read_obj(const std::string& path, const std::string& bytes, float scale) {
  Polygons out;
  size_t at = 0, line_no = 0;
  std::string line;
  std::vector<std::string_view> words;
  const auto fail = [&](const std::string& what) {
    throw Error("cannot read mesh file '" + path + "': line " + std::to_string(line_no) + ": " + what +
                "; fix the line, or export the file again if it is damaged");
  };
  while (at < bytes.size()) {
    line.clear();
    for (;;) {  // one logical line, continuations joined
      size_t end = bytes.find('\n', at);
      if (end == std::string::npos) end = bytes.size();
      ++line_no;
      std::string_view piece(bytes.data() + at, end - at);
      at = end + 1;
      while (!piece.empty() && is_space(piece.back())) piece.remove_suffix(1);
      if (!piece.empty() && piece.back() == '\\' && at < bytes.size()) {
        piece.remove_suffix(1);
        line.append(piece).push_back(' ');
        continue;
      }
      line.append(piece);
      break;
    }
    const size_t hash = line.find('#');
    if (hash != std::string::npos) line.resize(hash);
    split_words(
        line, [](char c) { return is_space(c) || c == '\0'; }, words);
    if (words.empty()) continue;
    const std::string_view key = words[0];
    if (key == "v") {
      if (words.size() < 4) fail("a vertex needs three coordinates, it has " + std::to_string(words.size() - 1));
      Vec3f p;
      for (int k = 0; k < 3; ++k) {
        double x = 0;
        if (!parse(words[1 + k], x) || !std::isfinite(static_cast<float>(x * scale)))
          fail("vertex coordinate " + std::to_string(k + 1) + " is not a finite number");
        p[k] = static_cast<float>(x * scale);
      }
      out.positions.push_back(p);
    } else if (key == "f") {
      if (words.size() < 4) {
        ++out.skipped_primitives;  // one or two corners: a point or a line
        continue;
      }
      for (size_t k = 1; k < words.size(); ++k) {
        const std::string_view w = words[k].substr(0, words[k].find('/'));
        int64_t i = 0;
        if (!parse(w, i) || i == 0)
          fail("face corner " + std::to_string(k) + " is not a vertex number (1 and up, or negative from the end)");
        const auto n = static_cast<int64_t>(out.positions.size());
        if (i < 0 && -i > n)
          fail("face corner " + std::to_string(k) + " counts back " + std::to_string(-i) + " vertices, past the " +
               std::to_string(n) + " so far");
        out.corners.push_back(i > 0 ? i - 1 : n + i);
      }
      out.ends.push_back(out.corners.size());
    } else if (key == "l" || key == "p") {
      ++out.skipped_primitives;
    }
  }
  return out;
}

// ---- .ply ----------------------------------------------------------------------------------

// Bytes of a PLY scalar type; 0 for an unknown name.
size_t ply_type_size(std::string_view t) {
  if (t == "char" || t == "uchar" || t == "int8" || t == "uint8") return 1;
  if (t == "short" || t == "ushort" || t == "int16" || t == "uint16") return 2;
  if (t == "int" || t == "uint" || t == "int32" || t == "uint32" || t == "float" || t == "float32") return 4;
  if (t == "double" || t == "float64") return 8;
  return 0;
}

enum class PlyKind { kSigned, kUnsigned, kFloat };

PlyKind ply_kind(std::string_view t) {
  if (t == "float" || t == "float32" || t == "double" || t == "float64") return PlyKind::kFloat;
  if (t[0] == 'u') return PlyKind::kUnsigned;
  return PlyKind::kSigned;
}

struct PlyScalar {
  size_t size = 0;
  PlyKind kind = PlyKind::kSigned;
};

struct PlyProperty {
  std::string name;
  PlyScalar value;
  PlyScalar count;  // a list's count; size 0 for a scalar property
};

struct PlyElement {
  std::string name;
  uint64_t count = 0;
  std::vector<PlyProperty> properties;
};

// Reads the binary scalar at `p`.
double ply_binary(const char* p, const PlyScalar& s, bool little) {
  unsigned char b[8];
  for (size_t i = 0; i < s.size; ++i) b[i] = static_cast<unsigned char>(p[little ? i : s.size - 1 - i]);
  uint64_t u = 0;
  for (size_t i = 0; i < s.size; ++i) u |= uint64_t{b[i]} << (8 * i);
  if (s.kind == PlyKind::kFloat) {
    if (s.size == 4) {
      float f;
      const auto w = static_cast<uint32_t>(u);
      std::memcpy(&f, &w, 4);
      return f;
    }
    double d;
    std::memcpy(&d, &u, 8);
    return d;
  }
  if (s.kind == PlyKind::kUnsigned) return static_cast<double>(u);
  const int shift = static_cast<int>(64 - 8 * s.size);
  return static_cast<double>(static_cast<int64_t>(u << shift) >> shift);  // sign-extended
}

// The header (its element list), the whole data walked, the vertex x, y, z and the face element's
// index list kept. Every count is checked against the bytes there are before it is used.
Polygons read_ply(const std::string& path, const std::string& bytes, float scale) {
  const auto fail = [&](const std::string& what) {
    throw Error("cannot read mesh file '" + path + "': " + what +
                "; the file is truncated or damaged, export it again");
  };
  if (bytes.compare(0, 3, "ply") != 0 || bytes.size() < 4 || (bytes[3] != '\n' && bytes[3] != '\r'))
    fail("it does not begin with the line 'ply'");
  size_t body = std::string::npos, at = 0;
  std::string format;
  std::vector<PlyElement> elements;
  std::vector<std::string_view> words;
  while (body == std::string::npos) {
    size_t end = bytes.find('\n', at);
    if (end == std::string::npos) fail("its PLY header has no end_header line");
    std::string_view line(bytes.data() + at, end - at);
    at = end + 1;
    split_words(line, is_space, words);
    if (words.empty()) continue;
    const auto key = words[0];
    if (key == "end_header") {
      body = at;
    } else if (key == "format") {
      format = words.size() > 1 ? std::string(words[1]) : "";
    } else if (key == "element") {
      PlyElement e;
      int64_t n = -1;
      if (words.size() != 3 || !parse(words[2], n) || n < 0)
        fail("a header line 'element' is not 'element NAME COUNT'");
      e.name = std::string(words[1]);
      e.count = static_cast<uint64_t>(n);
      elements.push_back(e);
    } else if (key == "property") {
      if (elements.empty()) fail("a property comes before any element");
      PlyProperty p;
      const bool list = words.size() > 1 && words[1] == "list";
      if (words.size() != (list ? 5u : 3u))
        fail("a header line 'property' is not 'property TYPE NAME' or 'property list COUNT_TYPE TYPE NAME'");
      if (list) {
        p.count = {ply_type_size(words[2]), ply_kind(words[2])};
        if (!p.count.size || p.count.kind == PlyKind::kFloat) fail("a list's count type is not an integer type");
      }
      const auto type = words[list ? 3 : 1];
      p.value = {ply_type_size(type), ply_kind(type)};
      if (!p.value.size) fail("a property names an unknown type");
      p.name = std::string(words.back());
      elements.back().properties.push_back(p);
    }
  }
  const bool ascii = format == "ascii", little = format == "binary_little_endian";
  if (!ascii && !little && format != "binary_big_endian")
    fail("its format is not ascii, binary_little_endian or binary_big_endian");

  Polygons out;
  const PlyElement* vertex_element = nullptr;
  std::array<int, 3> xyz{-1, -1, -1};
  for (const auto& e : elements)
    if (e.name == "vertex" && !vertex_element) {
      vertex_element = &e;
      for (size_t k = 0; k < e.properties.size(); ++k)
        for (int c = 0; c < 3; ++c)
          if (e.properties[k].name == std::string(1, static_cast<char>('x' + c)) && !e.properties[k].count.size)
            xyz[c] = static_cast<int>(k);
      if (*std::min_element(xyz.begin(), xyz.end()) < 0) fail("its vertex element has no x, y and z properties");
    }
  if (!vertex_element) fail("its header declares no vertex element");

  std::vector<double> values;  // one element's values, lists flattened
  std::vector<size_t> starts;  // where each property's values start in `values`
  size_t pos = body;
  std::string_view token;
  const auto next_token = [&]() {
    while (pos < bytes.size() && (is_space(bytes[pos]) || bytes[pos] == '\n')) ++pos;
    size_t end = pos;
    while (end < bytes.size() && !is_space(bytes[end]) && bytes[end] != '\n') ++end;
    token = std::string_view(bytes.data() + pos, end - pos);
    pos = end;
    return !token.empty();
  };
  for (const auto& e : elements) {
    const bool is_vertex = &e == vertex_element, is_face = e.name == "face";
    int face_list = -1;
    if (is_face) {
      for (size_t k = 0; k < e.properties.size(); ++k)
        if (e.properties[k].count.size &&
            (face_list < 0 || e.properties[k].name == "vertex_indices" || e.properties[k].name == "vertex_index"))
          face_list = static_cast<int>(k);
      if (face_list < 0) fail("its face element has no list of vertex indices");
    }
    for (uint64_t i = 0; i < e.count; ++i) {
      const auto truncated = [&]() {
        fail("the header declares " + std::to_string(e.count) + " " + e.name +
             " elements but the data ends at number " + std::to_string(i + 1));
      };
      values.clear();
      starts.clear();
      for (const auto& p : e.properties) {
        uint64_t n = 1;
        if (p.count.size) {
          double c = 0;
          if (ascii) {
            if (!next_token()) truncated();
            if (!parse(token, c) || c < 0 || c != std::floor(c))
              fail("a list count in " + e.name + " " + std::to_string(i + 1) + " is not a whole number");
            if (c > static_cast<double>(bytes.size())) truncated();  // more values than bytes left
          } else {
            if (bytes.size() - pos < p.count.size) truncated();
            c = ply_binary(bytes.data() + pos, p.count, little);
            pos += p.count.size;
            if (c < 0) fail("a list count in " + e.name + " " + std::to_string(i + 1) + " is negative");
            if (c > static_cast<double>(bytes.size())) truncated();
          }
          n = static_cast<uint64_t>(c);
          if (n == 0 && is_face) fail(e.name + " " + std::to_string(i + 1) + " has no vertices");
        }
        starts.push_back(values.size());
        const bool keep = is_vertex || (is_face && &p == &e.properties[face_list]);
        if (ascii) {
          for (uint64_t k = 0; k < n; ++k) {
            if (!next_token()) truncated();
            double x = 0;
            if (!parse(token, x)) fail("a value of " + e.name + " " + std::to_string(i + 1) + " is not a number");
            if (keep) values.push_back(x);
          }
        } else {
          if ((bytes.size() - pos) / p.value.size < n) truncated();
          if (keep)
            for (uint64_t k = 0; k < n; ++k)
              values.push_back(ply_binary(bytes.data() + pos + k * p.value.size, p.value, little));
          pos += n * p.value.size;
        }
      }
      if (is_vertex) {
        Vec3f v;
        for (int c = 0; c < 3; ++c) {
          v[c] = static_cast<float>(values[starts[xyz[c]]] * scale);
          if (!std::isfinite(v[c])) fail("vertex " + std::to_string(i + 1) + " has a coordinate that is not finite");
        }
        out.positions.push_back(v);
      } else if (is_face) {
        const size_t from = starts[face_list],
                     to = static_cast<size_t>(face_list) + 1 < starts.size() ? starts[face_list + 1] : values.size();
        if (to - from < 3) {
          ++out.skipped_primitives;
          continue;
        }
        for (size_t k = from; k < to; ++k) {
          const double x = values[k];
          if (!(x >= 0 && x < 9.2e18) || x != std::floor(x))
            fail("face " + std::to_string(i + 1) + " has a vertex index that is not a whole number >= 0");
          out.corners.push_back(static_cast<int64_t>(x));
        }
        out.ends.push_back(out.corners.size());
      }
    }
  }
  return out;
}

#if HOIGPT_HAVE_ASSIMP
MeshFile read_with_assimp(const std::string& path, float scale) {
  Assimp::Importer importer;
  // Normals and texture coordinates are not needed: dropping them lets vertices join by position.
  importer.SetPropertyInteger(AI_CONFIG_PP_RVC_FLAGS, aiComponent_NORMALS | aiComponent_TEXCOORDS | aiComponent_COLORS |
                                                          aiComponent_TANGENTS_AND_BITANGENTS);
  const aiScene* scene =
      importer.ReadFile(path, aiProcess_RemoveComponent | aiProcess_Triangulate | aiProcess_JoinIdenticalVertices |
                                  aiProcess_PreTransformVertices | aiProcess_ValidateDataStructure);
  if (!scene || (scene->mFlags & AI_SCENE_FLAGS_INCOMPLETE))
    throw Error("cannot read mesh file '" + path + "': " + importer.GetErrorString() +
                "; give a Wavefront .obj or a .ply file, or another format assimp reads, and export it again "
                "if it is truncated or damaged");
  Polygons polygons;
  for (unsigned m = 0; m < scene->mNumMeshes; ++m) {
    const aiMesh* mesh = scene->mMeshes[m];
    const auto base = static_cast<int64_t>(polygons.positions.size());
    for (unsigned v = 0; v < mesh->mNumVertices; ++v) {
      const aiVector3D& p = mesh->mVertices[v];
      polygons.positions.push_back(Vec3f{p.x, p.y, p.z} * scale);
    }
    for (unsigned f = 0; f < mesh->mNumFaces; ++f) {
      const aiFace& face = mesh->mFaces[f];
      if (face.mNumIndices < 3) {
        ++polygons.skipped_primitives;
        continue;
      }
      for (unsigned k = 0; k < face.mNumIndices; ++k) polygons.corners.push_back(base + face.mIndices[k]);
      polygons.ends.push_back(polygons.corners.size());
    }
  }
  return assemble(polygons, path);
}
#endif

}  // namespace

#if HOIGPT_HAVE_ASSIMP
bool assimp_available() { return true; }
#else
bool assimp_available() { return false; }
#endif

MeshFile read_mesh_file(const std::string& path, const MeshFileOptions& options) {
  check(std::isfinite(options.scale) && options.scale > 0,
        "mesh file '" + path + "': scale " + std::to_string(options.scale) + " must be a finite number > 0");
  std::error_code ec;
  check(std::filesystem::is_regular_file(path, ec),
        "mesh file '" + path + "' does not exist (or is not a file); check the path");
  std::string ext = std::filesystem::path(path).extension().string();
  for (auto& c : ext) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  const bool own = (ext == ".obj" || ext == ".ply") && !options.through_assimp;
  MeshFile out;
  if (own) {
    const std::string bytes = read_file(path);
    out = assemble(ext == ".obj" ? read_obj(path, bytes, options.scale) : read_ply(path, bytes, options.scale), path);
  } else {
#if HOIGPT_HAVE_ASSIMP
    out = read_with_assimp(path, options.scale);
#else
    throw Error("cannot read mesh file '" + path + "': this hoigpt reads Wavefront .obj and .ply files, and '" + ext +
                "' only through assimp, which it was built without; convert the file to .obj or .ply, or " +
                "install libassimp-dev (scripts/setup.sh does) and build again");
#endif
  }
  check(!out.mesh.faces.empty(), "mesh file '" + path + "' holds no triangles (" +
                                     std::to_string(out.skipped_primitives) + " points or lines, " +
                                     std::to_string(out.degenerate_faces) +
                                     " faces without area); export the object's surface as polygons");
  validate(out.mesh, "mesh file '" + path + "'");
  return out;
}

}  // namespace hoi::geometry
