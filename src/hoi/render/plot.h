// Line plots of training curves (losses, code usage, metrics) as PNG-ready images, drawn with
// the built-in font so training runs can chart themselves without Python.
#pragma once
#include <optional>
#include <string>
#include <vector>

#include "hoi/render/image.h"

namespace hoi::render {

struct Series {
  std::string name;        // legend entry; empty = not in the legend
  std::vector<double> xs;  // same length as ys
  std::vector<double> ys;
  std::optional<Rgb> color;  // unset: series_color(index of the series)
};

struct PlotOptions {
  int width = 640;  // pixels
  int height = 400;
  std::string title;
  std::string x_label;      // under the x axis
  std::string y_label;      // above the y axis
  bool log_y = false;       // logarithmic y axis; points with y <= 0 are left out
  float line_width = 2.0f;  // pixels
};

// Draws the series on shared axes with ticks, grid, and a legend. Non-finite points (and
// non-positive ones with log_y) break a line. Throws hoi::Error naming the series when xs and
// ys differ in length, or when no series has a plottable point.
Image plot(const std::vector<Series>& series, const PlotOptions& options = {});

}  // namespace hoi::render
