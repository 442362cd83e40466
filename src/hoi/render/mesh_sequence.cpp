// Validation of a MeshSequence and its per-frame scenes.
#include "hoi/render/mesh_sequence.h"

#include <cmath>
#include <cstdio>

#include "hoi/core/error.h"

namespace hoi::render {
namespace {

bool finite(const Vec3f& v) { return std::isfinite(v.x) && std::isfinite(v.y) && std::isfinite(v.z); }

void check_faces(const std::vector<std::array<int32_t, 3>>& faces, size_t n_vertices, const std::string& name) {
  check(!faces.empty(), name + " has no faces; pass the mesh's triangles");
  for (size_t f = 0; f < faces.size(); ++f)
    for (int32_t v : faces[f])
      if (v < 0 || size_t(v) >= n_vertices)
        throw Error(name + ": face " + std::to_string(f) + " indexes vertex " + std::to_string(v) + " of " +
                    std::to_string(n_vertices) + "; fix the face list");
}

}  // namespace

int validate(const MeshSequence& seq, const std::string& what) {
  check(seq.fps > 0 && std::isfinite(seq.fps), what + ": fps = " + std::to_string(seq.fps) + " must be > 0");
  check(!seq.hands.empty() || !seq.parts.empty(), what + ": the sequence has no hands and no object parts");
  int frames = -1;
  auto agree = [&](int n, const std::string& name) {
    check(n >= 1, name + " has no frames");
    if (frames < 0) frames = n;
    check(n == frames, name + " has " + std::to_string(n) + " frames but an earlier track has " +
                           std::to_string(frames) + "; every track needs one entry per frame");
  };
  for (const HandTrack& h : seq.hands) {
    const std::string name = what + ": hand '" + h.name + "'";
    agree(int(h.frames.size()), name);
    const size_t nv = h.frames[0].size();
    check(nv > 0, name + " has no vertices");
    for (size_t t = 0; t < h.frames.size(); ++t) {
      if (h.frames[t].size() != nv)
        throw Error(name + " frame " + std::to_string(t) + " has " + std::to_string(h.frames[t].size()) +
                    " vertices but frame 0 has " + std::to_string(nv) + "; the topology must not change");
      for (const Vec3f& p : h.frames[t])
        if (!finite(p)) throw Error(name + " frame " + std::to_string(t) + " has a non-finite vertex");
    }
    check_faces(h.faces, nv, name);
  }
  for (const PartTrack& p : seq.parts) {
    const std::string name = what + ": object part '" + p.name + "'";
    agree(int(p.poses.size()), name);
    check(!p.mesh.vertices.empty(), name + " has no vertices");
    for (const Vec3f& v : p.mesh.vertices)
      if (!finite(v)) throw Error(name + " has a non-finite vertex");
    check_faces(p.mesh.faces, p.mesh.vertices.size(), name);
    for (size_t t = 0; t < p.poses.size(); ++t) {
      const RigidPose& pose = p.poses[t];
      bool ok = finite(pose.translation);
      for (const auto& row : pose.rotation.m)
        for (float v : row) ok = ok && std::isfinite(v);
      if (!ok) throw Error(name + " pose " + std::to_string(t) + " is not finite");
    }
  }
  return frames;
}

Scene frame_scene(const MeshSequence& seq, int t) {
  const int n = validate(seq, "frame_scene");
  check(t >= 0 && t < n, "frame_scene: frame " + std::to_string(t) + " is outside [0, " + std::to_string(n) + ")");
  Scene scene;
  for (const HandTrack& h : seq.hands) scene.meshes.push_back({TriMesh{h.frames[t], h.faces}, h.color});
  for (const PartTrack& p : seq.parts) {
    TriMesh m = p.mesh;
    for (Vec3f& v : m.vertices) v = p.poses[t].rotation * v + p.poses[t].translation;
    scene.meshes.push_back({std::move(m), p.color});
  }
  return scene;
}

Image render_filmstrip(const MeshSequence& seq, int n_panels, const PanelGridOptions& options) {
  const int n = validate(seq, "render_filmstrip");
  check(n_panels >= 1, "render_filmstrip: n_panels = " + std::to_string(n_panels) + " must be >= 1");
  std::vector<Panel> panels;
  for (int t : evenly_spaced(n, n_panels)) {
    char label[64];
    std::snprintf(label, sizeof(label), "t=%d %.2fs", t, double(t) / seq.fps);
    panels.push_back({frame_scene(seq, t), label});
  }
  PanelGridOptions o = options;
  o.framing = Framing::shared;
  return render_panels(panels, o);
}

}  // namespace hoi::render
