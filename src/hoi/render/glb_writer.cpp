// Builds the tinygltf model of glb_writer.h: one buffer, every buffer view 4-byte aligned,
// POSITION and animation-input accessors with min/max as the glTF 2.0 specification requires.
#include "hoi/render/glb_writer.h"

#include <tiny_gltf.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <sstream>

#include "hoi/core/error.h"
#include "hoi/core/files.h"
#include "hoi/render/normals.h"

namespace hoi::render {
namespace {

constexpr int kArrayBuffer = TINYGLTF_TARGET_ARRAY_BUFFER;
constexpr int kElementBuffer = TINYGLTF_TARGET_ELEMENT_ARRAY_BUFFER;
constexpr int kNoTarget = 0;

// x, y, z, w of a unit quaternion for a rotation matrix (Shepperd's method), re-normalised so
// rotations decoded from a network's 6D output still give a valid glTF rotation.
std::array<float, 4> quaternion(const Mat3f& r) {
  const auto& m = r.m;
  double tr = double(m[0][0]) + m[1][1] + m[2][2];
  double x, y, z, w;
  if (tr > 0) {
    double s = std::sqrt(tr + 1.0) * 2;
    w = 0.25 * s;
    x = (m[2][1] - m[1][2]) / s;
    y = (m[0][2] - m[2][0]) / s;
    z = (m[1][0] - m[0][1]) / s;
  } else if (m[0][0] > m[1][1] && m[0][0] > m[2][2]) {
    double s = std::sqrt(1.0 + m[0][0] - m[1][1] - m[2][2]) * 2;
    w = (m[2][1] - m[1][2]) / s;
    x = 0.25 * s;
    y = (m[0][1] + m[1][0]) / s;
    z = (m[0][2] + m[2][0]) / s;
  } else if (m[1][1] > m[2][2]) {
    double s = std::sqrt(1.0 + m[1][1] - m[0][0] - m[2][2]) * 2;
    w = (m[0][2] - m[2][0]) / s;
    x = (m[0][1] + m[1][0]) / s;
    y = 0.25 * s;
    z = (m[1][2] + m[2][1]) / s;
  } else {
    double s = std::sqrt(1.0 + m[2][2] - m[0][0] - m[1][1]) * 2;
    w = (m[1][0] - m[0][1]) / s;
    x = (m[0][2] + m[2][0]) / s;
    y = (m[1][2] + m[2][1]) / s;
    z = 0.25 * s;
  }
  double n = std::sqrt(x * x + y * y + z * z + w * w);
  check(n > 1e-6 && std::isfinite(n), "write_glb: an object pose rotation is degenerate; pass a rotation matrix");
  return {float(x / n), float(y / n), float(z / n), float(w / n)};
}

// Appends buffer views and accessors to the model's single buffer.
class ModelBuilder {
 public:
  ModelBuilder() {
    model_.asset.version = "2.0";
    model_.asset.generator = "hoigpt";
    model_.buffers.emplace_back();
  }
  tinygltf::Model& model() { return model_; }

  int view(const std::vector<float>& data, int target) { return view_bytes(data.data(), data.size() * 4, target); }
  int view(const std::vector<uint32_t>& data, int target) { return view_bytes(data.data(), data.size() * 4, target); }

  // `with_bounds`: min and max per component, required for POSITION and animation inputs.
  int floats(const std::vector<float>& data, int type, int components, int target, bool with_bounds) {
    tinygltf::Accessor a;
    a.bufferView = view(data, target);
    a.componentType = TINYGLTF_COMPONENT_TYPE_FLOAT;
    a.count = data.size() / components;
    a.type = type;
    if (with_bounds) {
      a.minValues.assign(components, std::numeric_limits<double>::infinity());
      a.maxValues.assign(components, -std::numeric_limits<double>::infinity());
      for (size_t i = 0; i < data.size(); ++i) {
        a.minValues[i % components] = std::min(a.minValues[i % components], double(data[i]));
        a.maxValues[i % components] = std::max(a.maxValues[i % components], double(data[i]));
      }
    }
    model_.accessors.push_back(a);
    return int(model_.accessors.size()) - 1;
  }

  int vec3(const std::vector<Vec3f>& v, bool with_bounds) {
    std::vector<float> flat;
    flat.reserve(3 * v.size());
    for (const Vec3f& p : v) flat.insert(flat.end(), {p.x, p.y, p.z});
    return floats(flat, TINYGLTF_TYPE_VEC3, 3, kArrayBuffer, with_bounds);
  }

  int indices(const std::vector<uint32_t>& idx) {
    tinygltf::Accessor a;
    a.bufferView = view(idx, kElementBuffer);
    a.componentType = TINYGLTF_COMPONENT_TYPE_UNSIGNED_INT;
    a.count = idx.size();
    a.type = TINYGLTF_TYPE_SCALAR;
    model_.accessors.push_back(a);
    return int(model_.accessors.size()) - 1;
  }

  int material(const std::string& name, Rgb c) {
    tinygltf::Material m;
    m.name = name;
    m.pbrMetallicRoughness.baseColorFactor = {srgb_to_linear(c.r), srgb_to_linear(c.g), srgb_to_linear(c.b), 1.0};
    m.pbrMetallicRoughness.metallicFactor = 0.0;
    m.pbrMetallicRoughness.roughnessFactor = 0.6;
    m.doubleSided = true;
    model_.materials.push_back(m);
    return int(model_.materials.size()) - 1;
  }

 private:
  int view_bytes(const void* data, size_t bytes, int target) {
    auto& buf = model_.buffers[0].data;
    while (buf.size() % 4) buf.push_back(0);
    tinygltf::BufferView v;
    v.buffer = 0;
    v.byteOffset = buf.size();
    v.byteLength = bytes;
    v.target = target;
    const auto* p = static_cast<const unsigned char*>(data);
    buf.insert(buf.end(), p, p + bytes);
    model_.bufferViews.push_back(v);
    return int(model_.bufferViews.size()) - 1;
  }

  tinygltf::Model model_;
};

std::vector<uint32_t> flat_indices(const std::vector<std::array<int32_t, 3>>& faces) {
  std::vector<uint32_t> out;
  out.reserve(3 * faces.size());
  for (const auto& f : faces) out.insert(out.end(), {uint32_t(f[0]), uint32_t(f[1]), uint32_t(f[2])});
  return out;
}

int add_node(tinygltf::Model& model, const std::string& name, int mesh) {
  tinygltf::Node n;
  n.name = name;
  n.mesh = mesh;
  model.nodes.push_back(n);
  return int(model.nodes.size()) - 1;
}

void add_channel(tinygltf::Animation& anim, int node, const std::string& path, int input, int output,
                 const std::string& interpolation) {
  tinygltf::AnimationSampler s;
  s.input = input;
  s.output = output;
  s.interpolation = interpolation;
  anim.samplers.push_back(s);
  tinygltf::AnimationChannel c;
  c.sampler = int(anim.samplers.size()) - 1;
  c.target_node = node;
  c.target_path = path;
  anim.channels.push_back(c);
}

}  // namespace

std::vector<uint8_t> encode_glb(const MeshSequence& seq, const GlbOptions& options) {
  const int frames = validate(seq, "write_glb");
  ModelBuilder b;
  tinygltf::Model& model = b.model();
  tinygltf::Animation anim;
  anim.name = "sequence";
  int times = -1;  // keyframe times accessor, shared by every sampler
  if (frames > 1) {
    std::vector<float> t(frames);
    for (int i = 0; i < frames; ++i) t[i] = float(i / double(seq.fps));
    times = b.floats(t, TINYGLTF_TYPE_SCALAR, 1, kNoTarget, true);
  }
  std::vector<int> children;

  for (const HandTrack& hand : seq.hands) {
    tinygltf::Primitive prim;
    prim.mode = TINYGLTF_MODE_TRIANGLES;
    prim.material = b.material(hand.name, hand.color);
    prim.indices = b.indices(flat_indices(hand.faces));
    const std::vector<Vec3f>& base = hand.frames[0];
    const std::vector<Vec3f> base_n = smooth_normals(base, hand.faces);
    prim.attributes["POSITION"] = b.vec3(base, true);
    prim.attributes["NORMAL"] = b.vec3(base_n, false);
    tinygltf::Value::Array target_names;
    for (int t = 1; t < frames; ++t) {
      const std::vector<Vec3f>& cur = hand.frames[t];
      const std::vector<Vec3f> cur_n = smooth_normals(cur, hand.faces);
      std::vector<Vec3f> dp(base.size()), dn(base.size());
      for (size_t v = 0; v < base.size(); ++v) {
        dp[v] = cur[v] - base[v];
        dn[v] = cur_n[v] - base_n[v];
      }
      prim.targets.push_back({{"POSITION", b.vec3(dp, true)}, {"NORMAL", b.vec3(dn, false)}});
      target_names.emplace_back("frame_" + std::to_string(t));
    }
    tinygltf::Mesh mesh;
    mesh.name = hand.name;
    mesh.primitives.push_back(prim);
    if (frames > 1) {
      mesh.weights.assign(frames - 1, 0.0);
      tinygltf::Value::Object extras;
      extras["targetNames"] = tinygltf::Value(target_names);
      mesh.extras = tinygltf::Value(extras);
    }
    model.meshes.push_back(mesh);
    const int node = add_node(model, hand.name, int(model.meshes.size()) - 1);
    children.push_back(node);
    if (frames > 1) {
      std::vector<float> w(size_t(frames) * (frames - 1), 0.0f);  // [T, T-1]
      for (int t = 1; t < frames; ++t) w[size_t(t) * (frames - 1) + (t - 1)] = 1.0f;
      add_channel(anim, node, "weights", times, b.floats(w, TINYGLTF_TYPE_SCALAR, 1, kNoTarget, false), "STEP");
    }
  }

  for (const PartTrack& part : seq.parts) {
    const ShadedMesh shaded = split_at_creases(part.mesh, options.crease_angle_deg);
    tinygltf::Primitive prim;
    prim.mode = TINYGLTF_MODE_TRIANGLES;
    prim.material = b.material(part.name, part.color);
    prim.indices = b.indices(shaded.indices);
    prim.attributes["POSITION"] = b.vec3(shaded.positions, true);
    prim.attributes["NORMAL"] = b.vec3(shaded.normals, false);
    tinygltf::Mesh mesh;
    mesh.name = part.name;
    mesh.primitives.push_back(prim);
    model.meshes.push_back(mesh);
    const int node = add_node(model, part.name, int(model.meshes.size()) - 1);
    children.push_back(node);
    std::vector<float> trans, rot;
    std::array<float, 4> prev{0, 0, 0, 1};
    for (int t = 0; t < frames; ++t) {
      const RigidPose& pose = part.poses[t];
      std::array<float, 4> q = quaternion(pose.rotation);
      // Keep consecutive quaternions in one hemisphere so interpolation takes the short way.
      if (t > 0 && q[0] * prev[0] + q[1] * prev[1] + q[2] * prev[2] + q[3] * prev[3] < 0)
        for (float& c : q) c = -c;
      prev = q;
      trans.insert(trans.end(), {pose.translation.x, pose.translation.y, pose.translation.z});
      rot.insert(rot.end(), q.begin(), q.end());
    }
    model.nodes[node].translation = {trans[0], trans[1], trans[2]};
    model.nodes[node].rotation = {rot[0], rot[1], rot[2], rot[3]};
    if (frames > 1) {
      add_channel(anim, node, "translation", times, b.floats(trans, TINYGLTF_TYPE_VEC3, 3, kNoTarget, false), "LINEAR");
      add_channel(anim, node, "rotation", times, b.floats(rot, TINYGLTF_TYPE_VEC4, 4, kNoTarget, false), "LINEAR");
    }
  }

  tinygltf::Node root;
  root.name = "hoi_root";
  root.children = children;
  if (options.y_up) root.rotation = {-std::sqrt(0.5), 0.0, 0.0, std::sqrt(0.5)};
  model.nodes.push_back(root);
  tinygltf::Scene scene;
  scene.name = "hoi";
  scene.nodes = {int(model.nodes.size()) - 1};
  model.scenes.push_back(scene);
  model.defaultScene = 0;
  if (!anim.channels.empty()) model.animations.push_back(anim);

  std::ostringstream os;
  tinygltf::TinyGLTF writer;
  check(writer.WriteGltfSceneToStream(&model, os, false, true), "write_glb: tinygltf could not serialise the model");
  const std::string s = os.str();
  return std::vector<uint8_t>(s.begin(), s.end());
}

void write_glb(const std::string& path, const MeshSequence& seq, const GlbOptions& options) {
  const auto bytes = encode_glb(seq, options);
  hoi::write_file_atomic(path, std::string(bytes.begin(), bytes.end()));
}

}  // namespace hoi::render
