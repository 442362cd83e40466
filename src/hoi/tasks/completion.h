// Scoring the completion tasks (Table 2) and the baselines that bound them from below: which
// frames a task had to produce, ADE / FDE of both hands' keypoints and the object's pose error on
// exactly those frames, and baseline completions made from the given frames alone.
#pragma once
#include <nlohmann/json.hpp>

#include <cstdint>
#include <string>

#include "hoi/data/dataset.h"
#include "hoi/hand/hand_model.h"
#include "hoi/tasks/examples.h"

namespace hoi::tasks {

// Frames [begin, end) of an n-frame sequence that `task` generates (the rest is given):
// prediction [P·f, n) with P = prediction_windows(W); interpolation [H·f, min(E·f, n)) with
// (H, E) = interpolation_windows(W); hands from object motion every frame (the object is given).
// W = ⌈n / f⌉ windows of f frames. Throws for text tasks or a sequence under 3 windows.
struct FrameSpan {
  int64_t begin = 0, end = 0;
};
FrameSpan produced_frames(Task task, int64_t n_frames, int64_t frames_per_code = 4);

// A baseline completion of `truth` that reads only its given frames:
//  - "hold" (prediction): every produced frame is the last given frame;
//  - "velocity" (prediction): every translation, articulation and rotation (object, wrists and
//    every hand joint) goes on at its velocity between the last two given frames;
//  - "linear" (interpolation): from the last given frame before the gap to the first after it,
//    translations and articulation linearly, rotations by slerp.
// The given frames are copied. Throws naming the kind when it does not fit the task.
data::HoiSequence complete_baseline(const data::HoiSequence& truth, Task task, const std::string& kind,
                                    int64_t frames_per_code = 4);
// The baseline for every sequence of `split`, written as a generated dataset folder `out` (ids
// as in the real split, so `eval complete` and `eval motion` read it).
void write_completion_baseline(const data::Dataset& dataset, Task task, const std::string& kind, const std::string& out,
                               const std::string& split = "test", int64_t frames_per_code = 4);

// ADE / FDE over the produced frames of every generated sequence (ids `<id>` or `<id>__<k>` of
// `split` in `real`, the same length as the real one): JSON {"task", "sequences", "generations",
// "frames", "ade_mm", "fde_mm" (both hands' 21 keypoints; FDE at the last produced frame),
// "object_translation_mm", "object_rotation_deg" (absent for handgen, whose object is given)},
// each {"mean", "ci95"} over generations. Errors name a generation that answers no sequence or
// whose length differs.
nlohmann::json evaluate_completion(const data::Dataset& real, const data::Dataset& generated, Task task,
                                   const hand::HandModel& left, const hand::HandModel& right,
                                   const std::string& split = "test", int64_t frames_per_code = 4);

}  // namespace hoi::tasks
