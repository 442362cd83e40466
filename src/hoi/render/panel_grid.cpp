// Tiling, labels and the framing policy of panel_grid.h.
#include "hoi/render/panel_grid.h"

#include <algorithm>
#include <cmath>
#include <optional>
#include <string>

#include "hoi/core/error.h"
#include "hoi/render/font.h"

namespace hoi::render {
namespace {

constexpr int kPad = 6;                   // pixels around label and title text
constexpr Rgb kSeparator{214, 218, 226};  // lines between cells

}  // namespace

int title_band_height(const TileOptions& o) { return o.title.empty() ? 0 : text_height(o.title_scale) + 2 * kPad + 4; }

int label_band_height(const TileOptions& o) { return text_height(o.label_scale) + 2 * kPad; }

Image tile_images(const std::vector<Image>& images, const std::vector<std::string>& labels, const TileOptions& o) {
  check(!images.empty(), "tile_images: no images to tile; pass at least one");
  check(o.columns >= 0 && o.label_scale >= 1 && o.title_scale >= 1,
        "tile_images: columns must be >= 0 and the font scales >= 1");
  const bool labelled = std::any_of(labels.begin(), labels.end(), [](const std::string& l) { return !l.empty(); });
  const int lh = labelled ? label_band_height(o) : 0;
  int cw = 0, ih = 0;
  for (const Image& im : images) {
    cw = std::max(cw, im.width);
    ih = std::max(ih, im.height);
  }
  const int ch = ih + lh;
  const int n = int(images.size());
  const int cols = o.columns > 0 ? std::min(o.columns, n) : n;
  const int rows = (n + cols - 1) / cols;
  const int band = title_band_height(o);
  Image out(cols * cw, rows * ch + band, o.background);
  if (band > 0) {
    std::string title = fit_text(o.title, out.width - 2 * kPad, o.title_scale);
    draw_text(out, (out.width - text_width(title, o.title_scale)) / 2, kPad + 2, title, colors::text, o.title_scale);
    out.fill_rect(0, band - 1, out.width, 1, kSeparator);
  }
  for (int i = 0; i < n; ++i) {
    const int x0 = (i % cols) * cw, y0 = band + (i / cols) * ch;
    out.blit(images[i], x0 + (cw - images[i].width) / 2, y0 + (ih - images[i].height) / 2);
    if (i < int(labels.size()) && !labels[i].empty()) {
      std::string label = fit_text(labels[i], cw - 2 * kPad, o.label_scale);
      draw_text(out, x0 + (cw - text_width(label, o.label_scale)) / 2, y0 + ih + kPad, label, colors::text,
                o.label_scale);
    }
    if (i % cols != cols - 1) out.fill_rect(x0 + cw - 1, y0, 1, ch, kSeparator);
    if (i / cols != rows - 1) out.fill_rect(x0, y0 + ch - 1, cw, 1, kSeparator);
  }
  return out;
}

Image render_panels(const std::vector<Panel>& panels, const PanelGridOptions& o) {
  check(!panels.empty(), "render_panels: no panels; pass at least one scene");
  const bool labelled = std::any_of(panels.begin(), panels.end(), [](const Panel& p) { return !p.label.empty(); });
  RenderOptions ro = o.render;
  ro.height -= labelled ? label_band_height(o.tile) : 0;
  check(ro.width >= 16 && ro.height >= 16,
        "render_panels: a panel of " + std::to_string(o.render.width) + "x" + std::to_string(o.render.height) +
            " leaves no room for the picture; make render.width and render.height larger");
  const float aspect = float(ro.width) / float(ro.height);
  std::vector<Image> images;
  std::vector<std::string> labels;
  images.reserve(panels.size());
  if (o.framing == Framing::shared) {
    std::optional<Aabb> box;
    for (const Panel& p : panels) {
      if (!has_vertices(p.scene)) continue;
      Aabb b = scene_bounds(p.scene);
      box = box ? Aabb{geometry::vmin(box->lo, b.lo), geometry::vmax(box->hi, b.hi)} : b;
    }
    check(box.has_value(), "render_panels: every panel's scene is empty; pass meshes with vertices");
    const Camera cam = frame_camera(*box, aspect, o.view);
    if (!ro.ground_z) ro.ground_z = box->lo.z;
    for (const Panel& p : panels) images.push_back(render(p.scene, cam, ro));
  } else {
    for (const Panel& p : panels) images.push_back(render(p.scene, ro, o.view));
  }
  for (const Panel& p : panels) labels.push_back(p.label);
  return tile_images(images, labels, o.tile);
}

std::vector<int> evenly_spaced(int n, int k) {
  check(n > 0 && k > 0, "evenly_spaced: n and k must be positive");
  if (k >= n) k = n;
  std::vector<int> out(k);
  for (int i = 0; i < k; ++i) out[i] = k == 1 ? 0 : int(std::lround(double(i) * (n - 1) / (k - 1)));
  return out;
}

}  // namespace hoi::render
