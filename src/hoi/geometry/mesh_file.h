// Reads triangle meshes from files (Wavefront .obj, .ply ASCII and binary, and what else assimp
// reads) into TriMesh, for objects imported from mesh files (`hoigpt objects import`).
#pragma once
#include <cstdint>
#include <string>

#include "hoi/geometry/mesh.h"

namespace hoi::geometry {

struct MeshFileOptions {
  float scale = 1;  // multiplies every coordinate: 0.001 turns millimetres (ARCTIC) into metres
};

struct MeshFile {
  TriMesh mesh;                   // triangles, identical vertices joined, degenerate faces dropped
  int64_t degenerate_faces = 0;   // faces dropped: a repeated vertex or (near) zero area
  int64_t skipped_primitives = 0; // points and lines in the file, which have no surface
};

// True when this build reads mesh files (it was configured with libassimp-dev installed).
bool mesh_files_supported();

// Reads `path`: polygons are triangulated and every mesh of the file is merged, in the file's own
// axes, times options.scale. Throws hoi::Error naming the file and the fix when it is missing,
// unreadable or truncated (with the reader's own message), holds no triangles, or when this build
// has no mesh reader.
MeshFile read_mesh_file(const std::string& path, const MeshFileOptions& options = {});

}  // namespace hoi::geometry
