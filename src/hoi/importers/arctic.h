// ARCTIC (Fan et al., CVPR 2023) in and out: `hoigpt data import arctic` reads the release's
// MoCap layout into a dataset folder, `hoigpt data export arctic` writes a dataset in that layout
// (docs/real-data.md). The layout, under the release's data folder ROOT (arctic_data/data):
//   raw_seqs/sNN/<object>_<action>_NN.mano.npy    pickled dict: "right" / "left" -> {"rot" [T,3],
//                                                 "pose" [T,45], "trans" [T,3] (m), "shape" [T,10] or [10]}
//   raw_seqs/sNN/<object>_<action>_NN.object.npy  [T,7]: articulation (rad), axis-angle rotation,
//                                                 translation (mm)
//   meta/object_vtemplates/<object>/top.obj, bottom.obj   the parts in the object's frame, mm; the
//                                                 top turns about the frame's z axis (rigid: mesh.obj)
//   splits_json/protocol_*.json                   {"train": [...], "val": [...], "test": [...]}
// at 30 fps, MANO fitted with flat_hand_mean=False.
#pragma once

#include <cstdint>
#include <ostream>
#include <string>
#include <utility>
#include <vector>

#include "hoi/importers/import_report.h"

namespace hoi::importers {

struct ArcticImportOptions {
  std::string root;                   // the release's data folder (with raw_seqs/ and meta/), or a folder above it
  std::string out;                    // dataset folder to write (must not hold a manifest yet)
  std::string mano_dir;               // MANO_RIGHT/LEFT.safetensors; "" = mean-shape wrist, no hands_mean
  std::vector<std::string> subjects;  // "s01" …; empty = every subject folder
  std::string split_file;             // {"train"/"val"/"test": ["s05/box_use_01" or "s05", …]}; unlisted = train
  std::string up = "auto";            // the release world's up axis: auto (estimated) | x | y | z | -x | -y | -z
  double fps = 30;                    // the release's frame rate
  int64_t max_sequences = 0;          // import at most this many (0 = all)
};

// Reads the sequences and object meshes, resamples to 20 fps (rotations by slerp), converts MANO
// parameters to hoigpt's hands (wrist = trans + J_0(shape); hands_mean added), turns the world so
// that `up` is +z with the support plane at z = 0 (the lowest point the object reaches), measures
// contact and writes captions from the action names. The objects go into OUT/objects/ as
// imported objects named arctic_<object>. Progress goes to `log`. Throws hoi::Error naming the
// file and the fix for a missing, truncated or mis-shaped file.
ImportReport import_arctic(const ArcticImportOptions& options, std::ostream& log);

struct ArcticExportOptions {
  std::string data;              // dataset folder to read
  std::string out;               // ROOT to write (raw_seqs/, meta/object_vtemplates/, splits_json/)
  std::string subject = "s01";   // the subject folder the sequences go to
  std::string up = "z";          // the written world's up axis (hoigpt's +z becomes it)
  std::string mano_dir;          // with MANO: trans from J_0(shape 0), pose less hands_mean
  std::vector<std::string> ids;  // sequences to write (empty = all)
};

struct ArcticExportReport {
  std::vector<std::pair<std::string, std::string>> names;  // dataset id -> "sNN/<object>_<action>_NN"
};

// Writes the dataset in ARCTIC's layout at 30 fps: each 30-fps sample is its nearest 20-fps frame
// moved on by that frame's velocity, so the importer's 30 -> 20 fps resampling returns the
// frames. Objects are written in millimetres in their canonical frames; the splits go to
// splits_json/protocol_hoigpt.json.
ArcticExportReport export_arctic(const ArcticExportOptions& options, std::ostream& log);

}  // namespace hoi::importers
