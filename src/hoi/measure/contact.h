// The geometry of an HOI sequence: hands skinned and the object posed in the world, and what is
// measured on them: per-frame penetration depth, hand-object distance, contact, and
// interpenetration volume. The data engine labels contact with it; evaluation reports it.
#pragma once
#include <torch/types.h>

#include "hoi/data/hoi_sequence.h"
#include "hoi/hand/hand_model.h"
#include "hoi/objects/object.h"

namespace hoi::measure {

// World-frame geometry of a sequence (translations plus the sequence's origin).
struct PosedSequence {
  torch::Tensor vertices[2];   // [T, V, 3] per side (index = static_cast<int>(Side))
  torch::Tensor keypoints[2];  // [T, 21, 3]
  torch::Tensor angle;         // [T] object articulation
  torch::Tensor rotation;      // [T, 3, 3] object rotation
  torch::Tensor translation;   // [T, 3] object translation (world)
};

// Skins both hands for every frame (in chunks, without autograd).
PosedSequence pose_sequence(const data::HoiSequence& seq, const hand::HandModel& left, const hand::HandModel& right);

struct ContactOptions {
  float contact_threshold_m = 0.005f;  // a hand touches the object where a vertex is this close
  int min_contact_vertices = 8;        // ... with at least this many vertices
};

struct FrameMeasures {
  torch::Tensor penetration_m[2];  // [T] deepest hand vertex inside the object (0 when none)
  torch::Tensor distance_m[2];     // [T] signed distance of the hand's closest vertex
  torch::Tensor contact[2];        // [T] bool, the hand touches the object
};

// Per-frame measures of a posed sequence against its object. The object's signed distance is
// evaluated for the hand vertices within 2 cm of its bounding sphere; for the others the distance
// to the sphere stands in (a lower bound). Penetration and contact are therefore exact, and so is
// distance_m whenever it is below 2 cm (above, it is a lower bound that is itself above 2 cm).
FrameMeasures measure_frames(const PosedSequence& posed, const objects::Object& object,
                             const ContactOptions& options = {});

// The same for one hand's vertices [T,V,3] (world) and object poses angle [T], rotation [T,3,3],
// translation [T,3].
struct SideMeasures {
  torch::Tensor penetration_m, distance_m, contact;  // [T] each
};
SideMeasures measure_vertices(const torch::Tensor& vertices, const torch::Tensor& angle, const torch::Tensor& rotation,
                              const torch::Tensor& translation, const objects::Object& object,
                              const ContactOptions& options = {});

// Volume (m³) where hand `side` of frame `t` and the object overlap, counting voxels of `pitch`
// metres (5 mm, the usual protocol) whose centres lie inside both (inside the hand mesh by
// generalised winding number, inside the object by its signed distance).
double interpenetration_volume(const PosedSequence& posed, const hand::HandModel& hand_model, hand::Side side,
                               int64_t t, const objects::Object& object, float pitch = 0.005f);

}  // namespace hoi::measure
