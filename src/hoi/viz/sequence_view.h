// An HOI sequence as the renderers see it: both hands skinned per frame and the object's parts on
// their rigid poses (render::MeshSequence), for filmstrips and animated .glb files of datasets.
#pragma once
#include "hoi/data/hoi_sequence.h"
#include "hoi/hand/hand_model.h"
#include "hoi/measure/contact.h"
#include "hoi/objects/object.h"
#include "hoi/render/mesh_sequence.h"

namespace hoi::viz {

// Hands "left_hand", "right_hand" (world vertices per frame, render::colors left/right_hand),
// then one track per object part named as the part: the bottom at (R, t), the top at
// (R · articulation_rotation(angle), t), as Object::posed_meshes composes them; fps of `seq`.
// Throws hoi::Error when `object` is not the sequence's object.
render::MeshSequence sequence_meshes(const data::HoiSequence& seq, const hand::HandModel& left,
                                     const hand::HandModel& right, const objects::Object& object);

// The same for a sequence already posed (measure::pose_sequence).
render::MeshSequence sequence_meshes(const measure::PosedSequence& posed, const hand::HandModel& left,
                                     const hand::HandModel& right, const objects::Object& object, float fps);

}  // namespace hoi::viz
