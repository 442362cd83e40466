// A small software rasteriser for previews of hands and objects: perspective camera, z-buffer,
// smooth/flat Lambert shading lit two-sided, outlines, and a soft ground with grid and shadow.
#pragma once
#include <optional>
#include <vector>

#include "hoi/geometry/mesh.h"
#include "hoi/render/image.h"

namespace hoi::render {

using geometry::Aabb;
using geometry::TriMesh;
using geometry::Vec3f;

struct SceneMesh {
  TriMesh mesh;                // world coordinates, z up, metres
  Rgb color = colors::object;  // sRGB albedo
};

struct Scene {
  std::vector<SceneMesh> meshes;
};

struct Camera {
  Vec3f eye{0.0f, -1.0f, 0.5f};
  Vec3f target{0.0f, 0.0f, 0.0f};
  Vec3f up{0.0f, 0.0f, 1.0f};
  float fov_y_deg = 30.0f;  // vertical field of view
};

// Where an automatically framed camera looks from.
struct ViewOptions {
  float azimuth_deg = -60.0f;   // camera direction around world z: 0 = from +x, -90 = from -y
  float elevation_deg = 25.0f;  // camera height above the horizon, in degrees
  float fov_y_deg = 30.0f;      // vertical field of view
  float margin = 1.1f;          // framed box is drawn this many times smaller than a tight fit
};

struct RenderOptions {
  int width = 320;  // output pixels
  int height = 320;
  int supersample = 2;                // render at N x N samples per pixel (anti-aliasing)
  Rgb background_top{236, 239, 244};  // vertical background gradient
  Rgb background_bottom{206, 212, 222};
  bool ground = true;             // draw the ground plane z = ground_z
  std::optional<float> ground_z;  // unset: the lowest vertex of the scene
  Rgb ground_color{226, 224, 218};
  float grid_spacing = 0.0f;       // metres between grid lines; 0: from the view size
  bool shadow = true;              // soft contact shadow of the meshes on the ground
  float ambient = 0.4f;            // light reaching faces turned away from the lamps
  float crease_angle_deg = 40.0f;  // sharper edges stay hard; 0 = flat, 180 = smooth
  bool outline = true;             // darken silhouettes and depth jumps
};

// Axis-aligned box around every vertex of the scenes; throws hoi::Error when they hold none.
Aabb scene_bounds(const std::vector<Scene>& scenes);
Aabb scene_bounds(const Scene& scene);
bool has_vertices(const Scene& scene);

// A camera looking at the centre of `box` from `view`'s direction, as close as it can be with
// the whole box inside the frame of the given aspect ratio (width / height).
Camera frame_camera(const Aabb& box, float aspect, const ViewOptions& view = {});

// Draws `scene` seen by `camera`. Throws hoi::Error naming the mesh when a face indexes outside
// its vertices or a vertex is not finite.
Image render(const Scene& scene, const Camera& camera, const RenderOptions& options = {});

// Draws `scene` with a camera framed on its own bounds (an empty scene shows only the ground).
Image render(const Scene& scene, const RenderOptions& options, const ViewOptions& view);

}  // namespace hoi::render
