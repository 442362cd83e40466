// GRAB (Taheri et al., ECCV 2020) in: `hoigpt data import grab` reads the release into a dataset
// folder (docs/real-data.md). The layout, under the release's folder ROOT (GRAB/):
//   grab/sN/<object>_<intent>_N.npz   np.savez of 0-d object arrays: "framerate" (120), "n_frames",
//                                     "obj_name", "motion_intent", and the dicts "rhand" / "lhand"
//                                     {"params": {"global_orient" [T,3], "hand_pose" [T,K] (PCA),
//                                     "transl" [T,3], "fullpose" [T,45]}, "vtemp": path},
//                                     "object" {"params": {"global_orient", "transl"}, "object_mesh": path}
//   tools/object_meshes/contact_meshes/<object>.ply   the object meshes, metres
// GRAB's object rotation acts on row vectors (x_world = x R(aa) + t); its MANO fits use
// flat_hand_mean=True.
#pragma once

#include <cstdint>
#include <ostream>
#include <string>
#include <vector>

#include "hoi/importers/import_report.h"

namespace hoi::importers {

struct GrabImportOptions {
  std::string root;                   // the release folder (with grab/ and tools/)
  std::string out;                    // dataset folder to write (must not hold a manifest yet)
  std::string mano_dir;               // MANO_RIGHT/LEFT.safetensors: PCA-only poses, J_0 of the subjects' betas
  std::vector<std::string> subjects;  // "s1" …; empty = every subject folder
  std::string split_file;             // {"train"/"val"/"test": ["s1/mug_pass_1" or "s1", …]}; unlisted = train
  std::string up = "auto";            // the release world's up axis: auto | x | y | z | -x | -y | -z
  int64_t max_sequences = 0;          // import at most this many (0 = all)
};

// Reads every sequence whole (GRAB's multi-action takes are kept), resamples 120 -> 20 fps,
// converts MANO (fullpose, or the PCA coefficients through MANO's components) to hoigpt's hands,
// places the world as the ARCTIC importer does, measures contact and writes captions from the
// intent. Objects go into OUT/objects/ as grab_<object>.
ImportReport import_grab(const GrabImportOptions& options, std::ostream& log);

// Three captions for a GRAB intent ("lift", "pass", "offhand", "drink", …) naming the hands in
// contact; an intent without a phrase of its own is said as "use the <object> to <intent>".
std::vector<std::string> grab_captions(const std::string& intent, const std::string& object, bool left, bool right);

}  // namespace hoi::importers
