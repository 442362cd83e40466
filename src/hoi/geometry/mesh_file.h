// Reads triangle meshes from files into TriMesh, for objects imported from mesh files (`hoigpt
// objects import`): Wavefront .obj and .ply (ASCII and binary) by its own reader, every other
// format assimp reads when the build has assimp.
#pragma once
#include <cstdint>
#include <string>

#include "hoi/geometry/mesh.h"

namespace hoi::geometry {

struct MeshFileOptions {
  float scale = 1;              // multiplies every coordinate: 0.001 turns millimetres (ARCTIC) into metres
  bool through_assimp = false;  // .obj and .ply through assimp too (the tests cross-check the two readers)
};

struct MeshFile {
  TriMesh mesh;                    // triangles, identical vertices joined, degenerate faces and unused vertices dropped
  int64_t degenerate_faces = 0;    // faces dropped: a repeated vertex or (near) zero area
  int64_t skipped_primitives = 0;  // points and lines in the file, which have no surface
};

// True when this build reads formats other than .obj and .ply (it was configured with
// libassimp-dev installed).
bool assimp_available();

// Reads `path`: polygons are triangulated and every mesh of the file is merged, in the file's own
// axes, times options.scale. Throws hoi::Error naming the file (and the line or element) and the
// fix when it is missing, unreadable, truncated or damaged, holds no triangles, or is of a format
// this build does not read.
MeshFile read_mesh_file(const std::string& path, const MeshFileOptions& options = {});

}  // namespace hoi::geometry
