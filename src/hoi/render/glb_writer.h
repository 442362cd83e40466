// Animated glTF 2.0 binary (.glb) export of a hands + object sequence, so generated HOI motion
// plays in Blender, three.js or any glTF viewer.
#pragma once
#include <cstdint>
#include <string>
#include <vector>

#include "hoi/render/mesh_sequence.h"

namespace hoi::render {

struct GlbOptions {
  bool y_up = true;             // root node turns the z-up world to glTF's y-up convention
  float crease_angle_deg = 40;  // object parts: edges sharper than this get split normals
};

// The file holds one scene, whose root node (rotated -90 deg about x when y_up) has one child
// per track:
//  - hand: a mesh whose base is frame 0 and whose morph target k-1 holds frame k minus frame 0
//    (POSITION and NORMAL), for k = 1..T-1; a "weights" channel with STEP interpolation sets
//    weight t-1 to 1 and the others to 0 at frame t.
//  - object part: its canonical mesh on a node animated by translation and rotation channels
//    (LINEAR).
// One material per track (its colour, double-sided), one animation "sequence" with keyframes at
// t / fps (none when T = 1). Throws hoi::Error as validate() does, or naming the path.
void write_glb(const std::string& path, const MeshSequence& seq, const GlbOptions& options = {});
std::vector<uint8_t> encode_glb(const MeshSequence& seq, const GlbOptions& options = {});

}  // namespace hoi::render
