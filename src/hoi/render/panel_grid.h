// Multi-panel pictures: filmstrips of a sequence's frames, rows of hand poses, galleries of
// objects. Each panel is a rendered scene; panels are tiled in rows with a label and a title.
#pragma once
#include <string>
#include <vector>

#include "hoi/render/image.h"
#include "hoi/render/rasterizer.h"

namespace hoi::render {

struct TileOptions {
  int columns = 0;      // cells per row; 0 = all in one row
  std::string title;    // drawn in a band above the cells; empty = no band
  int label_scale = 2;  // font pixel size of the cell labels
  int title_scale = 3;  // font pixel size of the title
  Rgb background = colors::white;
};

// Tiles `images` in cells as wide as the widest and as tall as the tallest image plus, when any
// label is non-empty, a label band under it (labels may be shorter than images). The result is
// columns x cell width by rows x cell height, plus the title band when there is a title.
Image tile_images(const std::vector<Image>& images, const std::vector<std::string>& labels,
                  const TileOptions& options = {});
int title_band_height(const TileOptions& options);  // 0 without a title
int label_band_height(const TileOptions& options);

enum class Framing {
  shared,     // one camera and one ground height for every panel: frames of one sequence,
              // poses compared at one scale
  per_panel,  // each panel framed on its own scene: galleries of objects of different sizes
};

struct Panel {
  Scene scene;
  std::string label;
};

struct PanelGridOptions {
  TileOptions tile;  // layout, title, labels
  Framing framing = Framing::shared;
  RenderOptions render;  // render.width x render.height = one panel, label included
  ViewOptions view;      // direction of the automatically framed camera(s)
};

// Renders every panel and tiles them: the picture is columns x render.width by
// rows x render.height (+ the title band); a panel's label takes the bottom label_band_height
// pixels of it. Throws hoi::Error when `panels` is empty, or, with shared framing, when no
// panel holds a vertex.
Image render_panels(const std::vector<Panel>& panels, const PanelGridOptions& options = {});

// k indices spread evenly over [0, n), first and last included (all of them when k >= n):
// which frames of a sequence a filmstrip shows.
std::vector<int> evenly_spaced(int n, int k);

}  // namespace hoi::render
