// Loads the WebXR generic hand: reads the glTF skin with tinygltf, builds the rest mesh from the
// bind pose, folds the 25 WebXR joints onto MANO's 16 and moves everything to the canonical frame.
#include "hoi/hand/webxr_hand.h"

#include <filesystem>

#include <tiny_gltf.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstring>
#include <map>
#include <vector>

#include "hoi/core/error.h"
#include "hoi/core/files.h"
#include "hoi/geometry/rigid.h"
#include "hoi/hand/skinning.h"

namespace hoi::hand {
namespace {

using geometry::Vec3f;

// A 3x4 affine map in double precision (glTF node and bind matrices).
struct Affine {
  double m[3][4] = {{1, 0, 0, 0}, {0, 1, 0, 0}, {0, 0, 1, 0}};

  Affine operator*(const Affine& o) const {
    Affine r;
    for (int i = 0; i < 3; ++i)
      for (int j = 0; j < 4; ++j) {
        double s = j == 3 ? m[i][3] : 0.0;
        for (int k = 0; k < 3; ++k) s += m[i][k] * o.m[k][j];
        r.m[i][j] = s;
      }
    return r;
  }
  std::array<double, 3> apply(const std::array<double, 3>& p) const {
    std::array<double, 3> r{};
    for (int i = 0; i < 3; ++i) r[i] = m[i][0] * p[0] + m[i][1] * p[1] + m[i][2] * p[2] + m[i][3];
    return r;
  }
  std::array<double, 3> column(int j) const { return {m[0][j], m[1][j], m[2][j]}; }
};

Affine from_column_major(const double* c) {
  Affine a;
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 4; ++j) a.m[i][j] = c[j * 4 + i];
  return a;
}

Affine local_transform(const tinygltf::Node& n) {
  if (n.matrix.size() == 16) return from_column_major(n.matrix.data());
  Affine a;
  double x = 0, y = 0, z = 0, w = 1;
  if (n.rotation.size() == 4) x = n.rotation[0], y = n.rotation[1], z = n.rotation[2], w = n.rotation[3];
  const double R[3][3] = {{1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)},
                          {2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)},
                          {2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)}};
  for (int i = 0; i < 3; ++i) {
    for (int j = 0; j < 3; ++j) a.m[i][j] = R[i][j] * (n.scale.size() == 3 ? n.scale[j] : 1.0);
    a.m[i][3] = n.translation.size() == 3 ? n.translation[i] : 0.0;
  }
  return a;
}

// World transform of every node (the scene graph's parent chain applied).
std::vector<Affine> world_transforms(const tinygltf::Model& g, const std::string& path) {
  const size_t n = g.nodes.size();
  std::vector<int> parent(n, -1);
  for (size_t i = 0; i < n; ++i)
    for (int c : g.nodes[i].children) {
      check(c >= 0 && static_cast<size_t>(c) < n && parent[static_cast<size_t>(c)] < 0,
            path + ": node '" + g.nodes[i].name + "' lists a bad or shared child " + std::to_string(c) +
                "; the file is not a valid glTF tree");
      parent[static_cast<size_t>(c)] = static_cast<int>(i);
    }
  // Walked without recursion (a file may chain its nodes arbitrarily deep): the chain of a node's
  // unfinished ancestors, then their transforms from the top down.
  std::vector<Affine> world(n);
  std::vector<int> state(n, 0);  // 0 todo, 1 on the current chain, 2 done
  std::vector<size_t> chain;
  for (size_t start = 0; start < n; ++start) {
    chain.clear();
    for (int i = static_cast<int>(start); i >= 0; i = parent[static_cast<size_t>(i)]) {
      const auto u = static_cast<size_t>(i);
      if (state[u] == 2) break;
      check(state[u] != 1, path + ": the node graph has a cycle at '" + g.nodes[u].name + "'");
      state[u] = 1;
      chain.push_back(u);
    }
    for (auto it = chain.rbegin(); it != chain.rend(); ++it) {
      const size_t i = *it;
      const Affine local = local_transform(g.nodes[i]);
      world[i] = parent[i] >= 0 ? world[static_cast<size_t>(parent[i])] * local : local;
      state[i] = 2;
    }
  }
  return world;
}

// One value of type T at `q` (glTF buffers are little-endian and unaligned), as a double.
template <typename T>
double load_as(const unsigned char* q) {
  T x;
  std::memcpy(&x, q, sizeof(T));
  return static_cast<double>(x);
}

// Accessor `index` as count x `components` doubles; normalised integers scaled as glTF defines.
std::vector<double> read_accessor(const tinygltf::Model& g, int index, int components, const std::string& what,
                                  const std::string& path) {
  const std::string where = path + ": " + what;
  check(index >= 0 && static_cast<size_t>(index) < g.accessors.size(), where + " has no valid accessor");
  const tinygltf::Accessor& acc = g.accessors[static_cast<size_t>(index)];
  check(!acc.sparse.isSparse, where + " uses a sparse accessor, which hoigpt does not read");
  check(tinygltf::GetNumComponentsInType(static_cast<uint32_t>(acc.type)) == components,
        where + " has " + std::to_string(tinygltf::GetNumComponentsInType(static_cast<uint32_t>(acc.type))) +
            " components per element, expected " + std::to_string(components));
  check(acc.bufferView >= 0 && static_cast<size_t>(acc.bufferView) < g.bufferViews.size(),
        where + " has no buffer view");
  const tinygltf::BufferView& view = g.bufferViews[static_cast<size_t>(acc.bufferView)];
  check(view.buffer >= 0 && static_cast<size_t>(view.buffer) < g.buffers.size(), where + " points at a missing buffer");
  const std::vector<unsigned char>& data = g.buffers[static_cast<size_t>(view.buffer)].data;
  const int csize = tinygltf::GetComponentSizeInBytes(static_cast<uint32_t>(acc.componentType));
  check(csize > 0, where + " has an unknown component type " + std::to_string(acc.componentType));
  const int stride = acc.ByteStride(view);
  check(stride > 0, where + " has an invalid byte stride");
  // Every bound in an order where no sum or product of the file's numbers can wrap: the view lies
  // in its buffer, the accessor's first element in its view, and the last one too.
  const size_t elem = static_cast<size_t>(csize) * static_cast<size_t>(components);
  const std::string past = where + " reads past the end of its buffer; the file is truncated or corrupt";
  check(view.byteOffset <= data.size() && view.byteLength <= data.size() - view.byteOffset, past);
  check(acc.byteOffset <= view.byteLength, past);
  const size_t room = view.byteLength - acc.byteOffset;  // bytes of the view from the accessor's start
  check(acc.count == 0 || (elem <= room && acc.count - 1 <= (room - elem) / static_cast<size_t>(stride)), past);
  const size_t begin = view.byteOffset + acc.byteOffset;
  std::vector<double> out(acc.count * static_cast<size_t>(components));
  for (size_t i = 0; i < acc.count; ++i) {
    const unsigned char* p = data.data() + begin + i * static_cast<size_t>(stride);
    for (int c = 0; c < components; ++c) {
      const unsigned char* q = p + c * csize;
      double v = 0;
      switch (acc.componentType) {
        case TINYGLTF_COMPONENT_TYPE_FLOAT: v = load_as<float>(q); break;
        case TINYGLTF_COMPONENT_TYPE_DOUBLE: v = load_as<double>(q); break;
        case TINYGLTF_COMPONENT_TYPE_UNSIGNED_BYTE: v = *q / (acc.normalized ? 255.0 : 1.0); break;
        case TINYGLTF_COMPONENT_TYPE_BYTE: {
          const double b = load_as<int8_t>(q);
          v = acc.normalized ? std::fmax(b / 127.0, -1.0) : b;
          break;
        }
        case TINYGLTF_COMPONENT_TYPE_UNSIGNED_SHORT: v = load_as<uint16_t>(q) / (acc.normalized ? 65535.0 : 1.0); break;
        case TINYGLTF_COMPONENT_TYPE_SHORT: {
          const double h = load_as<int16_t>(q);
          v = acc.normalized ? std::fmax(h / 32767.0, -1.0) : h;
          break;
        }
        case TINYGLTF_COMPONENT_TYPE_UNSIGNED_INT: v = load_as<uint32_t>(q); break;
        case TINYGLTF_COMPONENT_TYPE_INT: v = load_as<int32_t>(q); break;
        default: throw Error(where + " has an unsupported component type");
      }
      out[i * static_cast<size_t>(components) + static_cast<size_t>(c)] = v;
    }
  }
  return out;
}

// The WebXR hand joints and where each goes in MANO's skeleton: `joint` receives the node's skin
// weights; `keypoint` (or -1) is the MANO keypoint at the node's origin. The four non-thumb
// metacarpals stay rigid with the wrist; each *-tip node's weights fold into its distal joint.
struct JointMap {
  const char* name;
  int joint;
  int keypoint;
};
constexpr std::array<JointMap, 25> kWebxrJoints = {{
    {"wrist", kWrist, kWrist},
    {"thumb-metacarpal", kThumbCmc, kThumbCmc},
    {"thumb-phalanx-proximal", kThumbMcp, kThumbMcp},
    {"thumb-phalanx-distal", kThumbIp, kThumbIp},
    {"thumb-tip", kThumbIp, kThumbTip},
    {"index-finger-metacarpal", kWrist, -1},
    {"index-finger-phalanx-proximal", kIndexMcp, kIndexMcp},
    {"index-finger-phalanx-intermediate", kIndexPip, kIndexPip},
    {"index-finger-phalanx-distal", kIndexDip, kIndexDip},
    {"index-finger-tip", kIndexDip, kIndexTip},
    {"middle-finger-metacarpal", kWrist, -1},
    {"middle-finger-phalanx-proximal", kMiddleMcp, kMiddleMcp},
    {"middle-finger-phalanx-intermediate", kMiddlePip, kMiddlePip},
    {"middle-finger-phalanx-distal", kMiddleDip, kMiddleDip},
    {"middle-finger-tip", kMiddleDip, kMiddleTip},
    {"ring-finger-metacarpal", kWrist, -1},
    {"ring-finger-phalanx-proximal", kRingMcp, kRingMcp},
    {"ring-finger-phalanx-intermediate", kRingPip, kRingPip},
    {"ring-finger-phalanx-distal", kRingDip, kRingDip},
    {"ring-finger-tip", kRingDip, kRingTip},
    {"pinky-finger-metacarpal", kWrist, -1},
    {"pinky-finger-phalanx-proximal", kPinkyMcp, kPinkyMcp},
    {"pinky-finger-phalanx-intermediate", kPinkyPip, kPinkyPip},
    {"pinky-finger-phalanx-distal", kPinkyDip, kPinkyDip},
    {"pinky-finger-tip", kPinkyDip, kPinkyTip},
}};

Vec3f to_vec(const std::array<double, 3>& p) {
  return {static_cast<float>(p[0]), static_cast<float>(p[1]), static_cast<float>(p[2])};
}

// Where the skin's joints go: per skin joint its MANO joint, and the MANO keypoints and pad
// directions read from the joint nodes, in file coordinates.
struct SkinJoints {
  std::vector<int> mano_joint_of;
  std::array<std::array<double, 3>, kNumKeypoints> keypoints{};
  std::array<std::array<double, 3>, kNumJoints> pads{};
};

SkinJoints map_skin_joints(const tinygltf::Model& g, const tinygltf::Skin& skin, const std::vector<Affine>& world,
                           const std::string& path) {
  const size_t num_skin = skin.joints.size();
  std::map<std::string, size_t> skin_index;
  for (size_t k = 0; k < num_skin; ++k) {
    const int node = skin.joints[k];
    check(node >= 0 && static_cast<size_t>(node) < g.nodes.size(),
          path + ": skin joint " + std::to_string(k) + " points at a missing node");
    skin_index[g.nodes[static_cast<size_t>(node)].name] = k;
  }
  SkinJoints out;
  out.mano_joint_of.assign(num_skin, -1);
  for (const JointMap& jm : kWebxrJoints) {
    auto it = skin_index.find(jm.name);
    check(it != skin_index.end(), path + ": the skin has no joint named '" + jm.name +
                                      "'; this is not the WebXR generic hand (re-run `make setup`)");
    out.mano_joint_of[it->second] = jm.joint;
    const Affine& w = world[static_cast<size_t>(skin.joints[it->second])];
    if (jm.keypoint >= 0) out.keypoints[static_cast<size_t>(jm.keypoint)] = w.column(3);
    // WebXR joint frames: -Z along the bone, +Y out of the back of the hand, so -Y is the pad.
    if (jm.keypoint >= 0 && jm.keypoint < kNumJoints) {
      auto y = w.column(1);
      out.pads[static_cast<size_t>(jm.keypoint)] = {-y[0], -y[1], -y[2]};
    }
  }
  for (size_t k = 0; k < num_skin; ++k)
    check(out.mano_joint_of[k] >= 0,
          path + ": skin joint '" + g.nodes[static_cast<size_t>(skin.joints[k])].name + "' is not a WebXR hand joint");
  return out;
}

// Bind pose: the mesh as displayed is sum_k w_k World_k IBM_k v (glTF ignores the mesh node's
// own transform for skinned meshes). One map per skin joint.
std::vector<Affine> bind_transforms(const tinygltf::Model& g, const tinygltf::Skin& skin,
                                    const std::vector<Affine>& world, const std::string& path) {
  const size_t num_skin = skin.joints.size();
  std::vector<Affine> bind(num_skin);
  if (skin.inverseBindMatrices >= 0) {
    auto ibm = read_accessor(g, skin.inverseBindMatrices, 16, "inverseBindMatrices", path);
    check(ibm.size() == 16 * num_skin, path + ": inverseBindMatrices has " + std::to_string(ibm.size() / 16) +
                                           " matrices for " + std::to_string(num_skin) + " joints");
    for (size_t k = 0; k < num_skin; ++k)
      bind[k] = world[static_cast<size_t>(skin.joints[k])] * from_column_major(&ibm[16 * k]);
  } else {
    for (size_t k = 0; k < num_skin; ++k) bind[k] = world[static_cast<size_t>(skin.joints[k])];
  }
  return bind;
}

// The skinned mesh's vertices with their weights folded onto MANO's 16 joints: per vertex the
// weighted bind map (not yet divided by the weight sum) and the weight sum.
struct Skinning {
  std::vector<double> positions;  // V x 3, file coordinates
  std::vector<double> weights16;  // V x 16
  std::vector<Affine> vertex_bind;
  std::vector<double> weight_sum;
  int64_t num_vertices() const { return static_cast<int64_t>(positions.size() / 3); }
};

Skinning read_skinning(const tinygltf::Model& g, const tinygltf::Primitive& prim, const std::vector<Affine>& bind,
                       const std::vector<int>& mano_joint_of, const std::string& path) {
  const size_t num_skin = bind.size();
  auto attr = [&](const std::string& name) {
    auto it = prim.attributes.find(name);
    return it == prim.attributes.end() ? -1 : it->second;
  };
  Skinning sk;
  sk.positions = read_accessor(g, attr("POSITION"), 3, "POSITION", path);
  const int64_t V = sk.num_vertices();
  check(V > 0, path + ": the skinned mesh has no vertices");
  sk.weights16.assign(static_cast<size_t>(V) * kNumJoints, 0.0);
  sk.vertex_bind.resize(static_cast<size_t>(V));
  for (auto& a : sk.vertex_bind)
    for (auto& r : a.m)
      for (double& x : r) x = 0;
  sk.weight_sum.assign(static_cast<size_t>(V), 0.0);
  for (int set = 0; attr("JOINTS_" + std::to_string(set)) >= 0; ++set) {
    const std::string js = "JOINTS_" + std::to_string(set), ws = "WEIGHTS_" + std::to_string(set);
    const auto joints = read_accessor(g, attr(js), 4, js, path);
    const auto weights = read_accessor(g, attr(ws), 4, ws, path);
    check(joints.size() == sk.positions.size() / 3 * 4 && weights.size() == joints.size(),
          path + ": " + js + "/" + ws + " do not have one entry per vertex");
    for (int64_t v = 0; v < V; ++v)
      for (int c = 0; c < 4; ++c) {
        const size_t i = static_cast<size_t>(v) * 4 + static_cast<size_t>(c);
        const double w = weights[i];
        if (w == 0) continue;
        check(joints[i] >= 0 && joints[i] < static_cast<double>(num_skin),
              path + ": vertex " + std::to_string(v) + " is weighted to joint " +
                  std::to_string(static_cast<int64_t>(joints[i])) + ", outside the skin");
        const size_t k = static_cast<size_t>(joints[i]);
        sk.weights16[static_cast<size_t>(v) * kNumJoints + static_cast<size_t>(mano_joint_of[k])] += w;
        sk.weight_sum[static_cast<size_t>(v)] += w;
        for (int r = 0; r < 3; ++r)
          for (int q = 0; q < 4; ++q) sk.vertex_bind[static_cast<size_t>(v)].m[r][q] += w * bind[k].m[r][q];
      }
  }
  for (int64_t v = 0; v < V; ++v)
    check(sk.weight_sum[static_cast<size_t>(v)] > 0.5,
          path + ": vertex " + std::to_string(v) + " has skin weights summing to " +
              std::to_string(sk.weight_sum[static_cast<size_t>(v)]) + "; expected 1");
  return sk;
}

// The triangle list [F, 3] of the primitive, every index checked against the V vertices.
torch::Tensor read_faces(const tinygltf::Model& g, const tinygltf::Primitive& prim, int64_t V,
                         const std::string& path) {
  const auto indices = read_accessor(g, prim.indices, 1, "indices", path);
  check(!indices.empty() && indices.size() % 3 == 0,
        path + ": the index count " + std::to_string(indices.size()) + " is not a multiple of 3");
  const int64_t F = static_cast<int64_t>(indices.size() / 3);
  auto faces = torch::empty({F, 3}, torch::kLong);  // [F, 3]
  auto fa = faces.accessor<int64_t, 2>();
  for (int64_t f = 0; f < F; ++f)
    for (int c = 0; c < 3; ++c) {
      const double i = indices[static_cast<size_t>(3 * f + c)];
      check(i >= 0 && i < static_cast<double>(V), path + ": face " + std::to_string(f) + " indexes vertex " +
                                                      std::to_string(static_cast<int64_t>(i)) + " of " +
                                                      std::to_string(V));
      fa[f][c] = static_cast<int64_t>(i);
    }
  return faces;
}

// The deepest nesting of arrays and objects in a .glb's JSON chunk (strings skipped). tinygltf
// copies `extras` recursively, so a file nested thousands deep would overflow the stack there.
size_t glb_json_depth(const std::string& bytes) {
  if (bytes.size() < 20) return 0;  // too short to hold a chunk: tinygltf refuses it
  uint32_t length = 0;
  std::memcpy(&length, bytes.data() + 12, 4);
  const size_t end = 20 + std::min<size_t>(length, bytes.size() - 20);
  size_t depth = 0, deepest = 0;
  bool in_string = false;
  for (size_t i = 20; i < end; ++i) {
    const char c = bytes[i];
    if (in_string) {
      if (c == '\\')
        ++i;
      else if (c == '"')
        in_string = false;
    } else if (c == '"') {
      in_string = true;
    } else if (c == '[' || c == '{') {
      deepest = std::max(deepest, ++depth);
    } else if ((c == ']' || c == '}') && depth > 0) {
      --depth;
    }
  }
  return deepest;
}

}  // namespace

std::unique_ptr<WebxrHandModel> WebxrHandModel::load(const std::string& path, Side side) {
  tinygltf::Model g;
  tinygltf::TinyGLTF loader;
  std::string err, warn;
  // Read here, not by tinygltf: its file reader answers a folder or a missing path with std::bad_alloc.
  check(std::filesystem::is_regular_file(path),
        "hand model '" + path + "' is not a file; give a WebXR hand .glb (run `make setup` to fetch the WebXR hands)");
  const std::string bytes = read_file(path);
  constexpr size_t kMaxJsonDepth = 64;  // a WebXR hand's JSON nests 5 deep
  check(glb_json_depth(bytes) <= kMaxJsonDepth, path + ": the glTF JSON nests deeper than " +
                                                   std::to_string(kMaxJsonDepth) +
                                                   " levels; the file is corrupt (run `make setup` to fetch the "
                                                   "WebXR hand again)");
  check(loader.LoadBinaryFromMemory(&g, &err, &warn, reinterpret_cast<const unsigned char*>(bytes.data()),
                                    static_cast<unsigned int>(bytes.size()),
                                    std::filesystem::path(path).parent_path().string()),
        path + ": not a readable glTF binary (.glb): " + err + " (run `make setup` to fetch the WebXR hand again)");
  check(g.skins.size() == 1, path + ": expected one skin, found " + std::to_string(g.skins.size()));
  const tinygltf::Skin& skin = g.skins[0];
  int mesh_node = -1;
  for (size_t i = 0; i < g.nodes.size(); ++i)
    if (g.nodes[i].mesh >= 0 && g.nodes[i].skin == 0) mesh_node = static_cast<int>(i);
  check(mesh_node >= 0, path + ": no node carries the skinned mesh");
  const int mesh_index = g.nodes[static_cast<size_t>(mesh_node)].mesh;
  check(static_cast<size_t>(mesh_index) < g.meshes.size() &&
            g.meshes[static_cast<size_t>(mesh_index)].primitives.size() == 1,
        path + ": the skinned mesh must have exactly one primitive");
  const tinygltf::Primitive& prim = g.meshes[static_cast<size_t>(mesh_index)].primitives[0];
  check(prim.mode == -1 || prim.mode == TINYGLTF_MODE_TRIANGLES,
        path + ": the skinned mesh is not a triangle list (mode " + std::to_string(prim.mode) + ")");

  // Skin joints by name, the bind pose and the skinning weights.
  const std::vector<Affine> world = world_transforms(g, path);
  const SkinJoints joints = map_skin_joints(g, skin, world, path);
  const auto& keypoint_file = joints.keypoints;
  const auto& pad_file = joints.pads;
  const Skinning sk = read_skinning(g, prim, bind_transforms(g, skin, world, path), joints.mano_joint_of, path);
  const int64_t V = sk.num_vertices();

  // Canonical frame: wrist at the origin; x along the fingers (-middle direction for the right
  // hand), z toward the thumb side, y = z x x (palm facing -y on both hands).
  const Vec3f wrist = to_vec(keypoint_file[kWrist]);
  const Vec3f forward = normalized(to_vec(keypoint_file[kMiddleMcp]) - wrist);
  Vec3f radial = to_vec(keypoint_file[kIndexMcp]) - to_vec(keypoint_file[kPinkyMcp]);
  radial = normalized(radial - forward * dot(radial, forward));
  const Vec3f ex = side == Side::kRight ? -forward : forward;
  const Vec3f ez = radial;
  const Vec3f ey = cross(ez, ex);
  auto canonical = [&](const std::array<double, 3>& p) {
    Vec3f d = to_vec(p) - wrist;
    return Vec3f{dot(ex, d), dot(ey, d), dot(ez, d)};
  };
  auto canonical_dir = [&](const std::array<double, 3>& d) {
    Vec3f u = to_vec(d);
    return normalized(Vec3f{dot(ex, u), dot(ey, u), dot(ez, u)});
  };

  std::unique_ptr<WebxrHandModel> m(new WebxrHandModel());
  m->side_ = side;
  m->kind_ = "webxr";
  m->source_ = path;
  m->template_vertices_ = torch::empty({V, 3});          // [V, 3]
  m->skinning_weights_ = torch::empty({V, kNumJoints});  // [V, 16]
  auto tv = m->template_vertices_.accessor<float, 2>();
  auto sw = m->skinning_weights_.accessor<float, 2>();
  for (int64_t v = 0; v < V; ++v) {
    const size_t vi = static_cast<size_t>(v);
    const double s = sk.weight_sum[vi];
    Affine b = sk.vertex_bind[vi];
    for (auto& r : b.m)
      for (double& x : r) x /= s;
    Vec3f p = canonical(b.apply({sk.positions[3 * vi], sk.positions[3 * vi + 1], sk.positions[3 * vi + 2]}));
    tv[v][0] = p.x, tv[v][1] = p.y, tv[v][2] = p.z;
    for (int j = 0; j < kNumJoints; ++j)
      sw[v][j] = static_cast<float>(sk.weights16[vi * kNumJoints + static_cast<size_t>(j)] / s);
  }
  m->rest_keypoints_ = torch::empty({kNumKeypoints, 3});  // [21, 3]
  auto kp = m->rest_keypoints_.accessor<float, 2>();
  for (int i = 0; i < kNumKeypoints; ++i) {
    Vec3f p = canonical(keypoint_file[static_cast<size_t>(i)]);
    kp[i][0] = p.x, kp[i][1] = p.y, kp[i][2] = p.z;
  }
  m->rest_joints_ = m->rest_keypoints_.narrow(0, 0, kNumJoints).clone();       // [16, 3]
  m->rest_tips_ = m->rest_keypoints_.narrow(0, kNumJoints, kNumTips).clone();  // [5, 3]

  // The thumb lies on the palm side (-y); the mirror hand would put it at +y.
  const double thumb_y = (kp[kThumbMcp][1] + kp[kThumbIp][1] + kp[kThumbTip][1]) / 3.0;
  check(thumb_y < 0, path + ": this looks like a " + side_name(side == Side::kLeft ? Side::kRight : Side::kLeft) +
                         " hand, but it was loaded as the " + side_name(side) + " one; pass the matching side or file");

  auto pads = torch::empty({kNumJoints, 3});  // [16, 3]
  auto pa = pads.accessor<float, 2>();
  for (int j = 0; j < kNumJoints; ++j) {
    Vec3f d = canonical_dir(pad_file[static_cast<size_t>(j)]);
    pa[j][0] = d.x, pa[j][1] = d.y, pa[j][2] = d.z;
  }
  m->anatomy_ = HandAnatomy::build(side, m->rest_keypoints_, pads);

  m->faces_ = read_faces(g, prim, V, path);

  m->canonical_from_file_ = torch::tensor({ex.x, ex.y, ex.z, ey.x, ey.y, ey.z, ez.x, ez.y, ez.z})
                                .reshape({3, 3});               // [3, 3], rows = canonical axes in file space
  m->file_wrist_ = torch::tensor({wrist.x, wrist.y, wrist.z});  // [3]
  return m;
}

HandOutput WebxrHandModel::forward(const torch::Tensor& rotations, const torch::Tensor& translation,
                                   const torch::Tensor& betas) const {
  check_forward_inputs(rotations, translation, betas);
  const auto opt = rotations.options();
  auto J = rest_joints_.to(opt);  // [16, 3]
  Kinematics fk = forward_kinematics(rotations, J);
  HandOutput out;
  out.vertices = skin_vertices(fk, J, template_vertices_.to(opt), skinning_weights_.to(opt));  // [B, V, 3]
  out.joints = fk.positions;                                                                   // [B, 16, 3]
  out.keypoints = torch::cat({fk.positions, attach_tips(fk, J, rest_tips_.to(opt))}, 1);       // [B, 21, 3]
  out.joint_rotations = fk.rotations;                                                          // [B, 16, 3, 3]
  add_translation(out, translation);
  return out;
}

void WebxrHandModel::to(torch::Device device) {
  HandModel::to(device);
  rest_tips_ = rest_tips_.to(device);
  canonical_from_file_ = canonical_from_file_.to(device);
  file_wrist_ = file_wrist_.to(device);
}

}  // namespace hoi::hand
