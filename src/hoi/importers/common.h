// What the importers of captured data sets share: the release's objects imported from their
// meshes, a captured sequence placed in hoigpt's world (z up, support at z = 0, 20 fps), contact
// measured as the data engine measures it, captions naming the hands in contact, split files.
#pragma once

#include <torch/types.h>

#include <array>
#include <map>
#include <memory>
#include <string>
#include <vector>

#include "hoi/data/dataset.h"
#include "hoi/hand/hand_model.h"
#include "hoi/importers/mano_params.h"
#include "hoi/objects/object.h"
#include "hoi/objects/user_objects.h"

namespace hoi::importers {

// An object imported from a release's mesh files into DATASET/objects/.
struct ReleaseObject {
  std::shared_ptr<const objects::Object> object;
  torch::Tensor file_rotation;  // [3, 3]: canonical = file_rotation (file point, metres) + file_offset
  torch::Tensor file_offset;    // [3]
};
// Imports `options` and writes it as DATASET/objects/<name>.safetensors; warnings go to `warnings`.
ReleaseObject import_release_object(const objects::ImportOptions& options, const std::string& dataset,
                                    std::vector<std::string>& warnings);

// A sequence as a release holds it, in its world (metres) at its frame rate. The object pose is
// that of the mesh file's frame: x_world = R x_file + t.
struct CapturedSequence {
  HandTrack hands[2];   // [left, right]
  torch::Tensor angle;  // [T] articulation (radians; zeros for rigid objects)
  torch::Tensor R;      // [T, 3, 3]
  torch::Tensor t;      // [T, 3]
  double fps = 30;
};

// The sequence in hoigpt's world: turned by `up` ([3, 3], the release's up axis onto +z), the
// object pose carried to its canonical frame, lifted so that the lowest point the object reaches
// is z = 0, and resampled to 20 fps (rotations by slerp). Validated; `source` names it in errors.
data::HoiSequence place_in_world(const CapturedSequence& captured, const torch::Tensor& up, const ReleaseObject& object,
                                 const std::string& source);

// The hand models contact is measured with: MANO from `mano_dir` when given, else the WebXR hands.
struct ContactHands {
  std::unique_ptr<hand::HandModel> left, right;
  static ContactHands load(const std::string& mano_dir);
};
// Whether each hand touches the object anywhere in the sequence ([left, right]).
std::array<bool, 2> measure_contact(const data::HoiSequence& seq, const objects::Object& object,
                                    const ContactHands& hands);

// The manifest line of a take `subject`/`name` of release `source` ("arctic", "grab"): id
// "<subject>_<name>", one action span over the whole take with the hands in contact, and
// `source`, `<source>_sequence` and `subject` as extra fields.
data::SequenceInfo release_info(const std::string& source, const std::string& subject, const std::string& name,
                                const std::string& split, const std::string& action, std::vector<std::string> captions,
                                std::array<bool, 2> contact, int64_t n_frames);

// How a caption names an object ("capsulemachine" -> "capsule machine").
std::string display_name(const std::string& object);
// The caption's subject for the hands in contact ("The right hand", "Both hands", "The hands")
// and the verb agreeing with it: verb("lift") is "lifts" for one hand.
struct CaptionSubject {
  std::string who;
  bool one = false;
  std::string verb(const std::string& v) const { return one ? v + "s" : v; }
  static CaptionSubject of(bool left, bool right);
};

// A split file: {"train" | "val" | "test": ["<subject>/<sequence>" or "<subject>", …]}; a
// sequence listed nowhere is train. An empty path gives every sequence to train.
class SplitFile {
 public:
  static SplitFile read(const std::string& path);
  std::string split(const std::string& subject, const std::string& sequence) const;

 private:
  std::map<std::string, std::string> of_;
};

// The DATASET folder an importer may write: no manifest there yet.
void check_new_dataset(const std::string& dir, const std::string& command);

}  // namespace hoi::importers
