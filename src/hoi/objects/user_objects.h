// Objects imported from mesh files (`hoigpt objects import`): a rigid object from one mesh, or an
// articulated one from a bottom and a top mesh whose top turns about a hinge, put into the
// library's canonical frame and written as <name>.safetensors in a dataset's objects/ format.
#pragma once
#include <array>
#include <map>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "hoi/geometry/rigid.h"
#include "hoi/objects/object.h"

namespace hoi::objects {

struct ImportOptions {
  std::string name;                             // object name: letters, digits, '_', '-'; not a built-in one
  std::string mesh;                             // rigid: its mesh file (.obj, .ply); or give bottom and top
  std::string bottom;                           // articulated: the base part's mesh file
  std::string top;                              // articulated: the moving part's mesh file
  float scale = 1;                              // file units -> metres: 0.001 for millimetres (ARCTIC)
  std::string up = "z";                         // the files' up axis: x|y|z|-x|-y|-z (it becomes world +z)
  std::string axis = "z";                       // articulated: hinge direction in the files' axes, x|y|z|-x|-y|-z;
                                                // the top turns clockwise about it (ARCTIC: z)
  geometry::Vec3f pivot{0, 0, 0};               // articulated: a point on the hinge, in the files' units
  std::array<float, 2> range{0, 1.5707964f};    // articulated: the top's angles, radians [min, max]
  std::string description;                      // one line; "" = "imported from FILE"
  std::string display;                          // how a caption names it ("water bottle"); "" = the name
  int grid_resolution = 64;                     // signed-distance grid samples along the longest side
  float grid_padding = 0.015f;                  // metres of grid beyond the mesh bounds
};

// What the import found in one part's mesh file.
struct ImportedPart {
  std::string name;              // "bottom" | "top"
  std::string file;              // the mesh file it came from
  int64_t vertices = 0;          // after joining identical vertices
  int64_t faces = 0;             // triangles kept
  int64_t degenerate_faces = 0;  // faces without area, dropped
  int64_t boundary_edges = 0;    // edges of one face only: 0 means watertight
  bool flipped = false;          // its faces were wound inward and were turned outward
};

struct ImportResult {
  std::shared_ptr<const Object> object;         // the built object, its signed-distance grids ready
  std::vector<ImportedPart> parts;              // bottom, then top when articulated
  std::vector<std::string> warnings;            // holes, flipped faces, a size that suggests other units
  std::map<std::string, std::string> metadata;  // what save_user_object records of the sources
  // Where the files' points went: canonical = file_rotation (scale p) + file_offset (metres), so
  // importers can carry poses given for the files' frame over to the canonical one.
  geometry::Mat3f file_rotation;
  geometry::Vec3f file_offset{0, 0, 0};
};

// Reads the mesh files, moves them into the canonical frame (rigid: centred on the bounding box,
// up along +z; articulated: the hinge on the z axis through the origin), checks them (watertight,
// outward faces, enclosed volume, size) and builds the object. Throws hoi::Error naming the file,
// the option and the fix; what is usable but suspect becomes a warning.
ImportResult import_object(const ImportOptions& options);

// True for names an imported object may take: 1-64 letters, digits, '_' or '-'.
bool valid_object_name(const std::string& name);

// Writes `object` as `path` (DIR/<name>.safetensors), atomically. The tensors of a dataset's
// objects/ file (points [P,3], normals [P,3], point_parts [P] I64) and metadata (object, category,
// articulation_min, articulation_max), plus what rebuilds the object: <part>.vertices [V,3] F32,
// <part>.faces [F,3] I32, rest_rotation [3,3] F32, and format, description, origin = "user" and
// `metadata` (the source files and settings).
void save_user_object(const std::string& path, const Object& object,
                      const std::map<std::string, std::string>& metadata = {});

struct UserObjectFile {
  ObjectDefinition definition;
  std::map<std::string, std::string> metadata;  // everything the file records
};

// The object in `path` (DIR/<name>.safetensors, as save_user_object wrote it), or nullopt when
// the file is a dataset's record of an object (points and normals only, no `format`). Throws
// hoi::Error naming the file, the field and the fix when it is damaged or of another format.
std::optional<UserObjectFile> read_object_file(const std::string& path);
// The same, but a record without meshes is an error too.
UserObjectFile load_user_object(const std::string& path);

}  // namespace hoi::objects
