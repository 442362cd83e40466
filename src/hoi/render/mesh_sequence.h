// An animated hands + object sequence as plain meshes and rigid poses: what the exporters need,
// independent of the hand model and object library that produced it.
#pragma once
#include <array>
#include <cstdint>
#include <string>
#include <vector>

#include "hoi/geometry/mesh.h"
#include "hoi/render/image.h"
#include "hoi/render/panel_grid.h"
#include "hoi/render/rasterizer.h"

namespace hoi::render {

using geometry::Mat3f;

// One hand: a fixed topology whose vertices move every frame (skinned output).
struct HandTrack {
  std::string name = "right_hand";
  std::vector<std::array<int32_t, 3>> faces;  // shared by all frames
  std::vector<std::vector<Vec3f>> frames;     // [T][V] world vertices, z up, metres
  Rgb color = colors::right_hand;
};

// x_world = rotation * x_canonical + translation
struct RigidPose {
  Mat3f rotation;
  Vec3f translation;
};

// One rigid part of the object (the whole object, or an articulated object's bottom or top).
struct PartTrack {
  std::string name = "object";
  TriMesh mesh;                  // canonical frame
  std::vector<RigidPose> poses;  // [T]
  Rgb color = colors::object;
};

struct MeshSequence {
  std::vector<HandTrack> hands;  // usually left and right
  std::vector<PartTrack> parts;  // one or two object parts
  float fps = 20.0f;
};

// Checks that every track has the same number of frames T >= 1, that each hand keeps its vertex
// count, that faces index inside their vertices, values are finite and fps > 0; returns T.
// Throws hoi::Error naming `what` and the track otherwise.
int validate(const MeshSequence& seq, const std::string& what);

// The sequence's meshes at frame t (hands first, then parts), ready to render.
Scene frame_scene(const MeshSequence& seq, int t);

// A filmstrip of `n_panels` frames spread evenly over the sequence, one shared camera and ground,
// each panel labelled with its frame index and time ("t=12 0.60s").
Image render_filmstrip(const MeshSequence& seq, int n_panels, const PanelGridOptions& options = {});

}  // namespace hoi::render
