// Axes, 1-2-5 / decade ticks, lines and the legend of plot.h.
#include "hoi/render/plot.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>

#include "hoi/core/error.h"
#include "hoi/render/font.h"

namespace hoi::render {
namespace {

constexpr Rgb kAxis{90, 96, 108};
constexpr Rgb kGrid{228, 231, 236};

// Tick positions in axis units (log10 units for a log axis) covering [lo, hi].
std::vector<double> linear_ticks(double lo, double hi, int target) {
  double raw = (hi - lo) / std::max(1, target);
  double p = std::pow(10.0, std::floor(std::log10(raw)));
  double m = raw / p;
  double step = p * (m < 1.5 ? 1 : m < 3.5 ? 2 : m < 7.5 ? 5 : 10);
  std::vector<double> ticks;
  for (double t = std::ceil(lo / step - 1e-9) * step; t <= hi + 1e-9 * step; t += step)
    ticks.push_back(std::fabs(t) < 1e-12 * step ? 0.0 : t);
  return ticks;
}

std::vector<double> log_ticks(double lo, double hi) {
  std::vector<double> ticks;
  int d_lo = int(std::ceil(lo - 1e-9)), d_hi = int(std::floor(hi + 1e-9));
  int stride = std::max(1, (d_hi - d_lo + 1 + 7) / 8);
  for (int d = d_lo; d <= d_hi; d += stride) ticks.push_back(d);
  if (ticks.size() < 3) {  // less than two decades: add 2x and 5x
    for (int d = int(std::floor(lo)); d <= int(std::ceil(hi)); ++d)
      for (double m : {2.0, 5.0}) {
        double t = d + std::log10(m);
        if (t >= lo && t <= hi) ticks.push_back(t);
      }
    std::sort(ticks.begin(), ticks.end());
  }
  if (ticks.size() < 2) return linear_ticks(lo, hi, 4);
  return ticks;
}

std::string format_number(double v) {
  if (v == 0) return "0";
  char buf[32];
  double a = std::fabs(v);
  if (a >= 1e5 || a < 1e-3) {
    int e = int(std::floor(std::log10(a)));
    double m = v / std::pow(10.0, e);
    if (std::fabs(std::fabs(m) - 1) < 1e-6)
      std::snprintf(buf, sizeof(buf), "%se%d", m < 0 ? "-1" : "1", e);
    else
      std::snprintf(buf, sizeof(buf), "%.3ge%d", m, e);
  } else {
    std::snprintf(buf, sizeof(buf), "%.4g", v);
  }
  return buf;
}

bool plottable(double x, double y, bool log_y) { return std::isfinite(x) && std::isfinite(y) && (!log_y || y > 0); }

}  // namespace

Image plot(const std::vector<Series>& series, const PlotOptions& o) {
  check(o.width >= 160 && o.height >= 120, "plot: the image must be at least 160x120 pixels");
  double x_lo = std::numeric_limits<double>::infinity(), x_hi = -x_lo, y_lo = x_lo, y_hi = -x_lo;
  for (const Series& s : series) {
    check(s.xs.size() == s.ys.size(), "plot: series '" + s.name + "' has " + std::to_string(s.xs.size()) +
                                          " x values but " + std::to_string(s.ys.size()) +
                                          " y values; pass one y per x");
    for (size_t i = 0; i < s.xs.size(); ++i) {
      if (!plottable(s.xs[i], s.ys[i], o.log_y)) continue;
      double y = o.log_y ? std::log10(s.ys[i]) : s.ys[i];
      x_lo = std::min(x_lo, s.xs[i]);
      x_hi = std::max(x_hi, s.xs[i]);
      y_lo = std::min(y_lo, y);
      y_hi = std::max(y_hi, y);
    }
  }
  check(x_lo <= x_hi,
        std::string("plot: no series has a finite point") + (o.log_y ? " with y > 0 (the y axis is logarithmic)" : ""));
  if (x_hi - x_lo < 1e-12) {
    x_lo -= 0.5;
    x_hi += 0.5;
  }
  if (y_hi - y_lo < 1e-12 * std::max(1.0, std::fabs(y_hi))) {
    double pad = o.log_y ? 0.5 : std::max(0.5, 0.1 * std::fabs(y_hi));
    y_lo -= pad;
    y_hi += pad;
  } else {
    double pad = 0.05 * (y_hi - y_lo);
    y_lo -= pad;
    y_hi += pad;
  }

  Image img(o.width, o.height, colors::white);
  const std::vector<double> xt = linear_ticks(x_lo, x_hi, 6);
  const std::vector<double> yt = o.log_y ? log_ticks(y_lo, y_hi) : linear_ticks(y_lo, y_hi, 5);
  std::vector<std::string> y_names;
  int y_label_w = 0;
  for (double t : yt) {
    y_names.push_back(format_number(o.log_y ? std::pow(10.0, t) : t));
    y_label_w = std::max(y_label_w, text_width(y_names.back()));
  }
  // Plot area in pixels.
  const int left = y_label_w + 16, right = o.width - 16;
  const int top = (o.title.empty() ? 12 : 34) + (o.y_label.empty() ? 0 : 12);
  const int bottom = o.height - (o.x_label.empty() ? 24 : 40);
  check(right - left > 40 && bottom - top > 40, "plot: the image is too small for its labels");
  auto px = [&](double x) { return float(left + (x - x_lo) / (x_hi - x_lo) * (right - left)); };
  auto py = [&](double y) { return float(bottom - (y - y_lo) / (y_hi - y_lo) * (bottom - top)); };

  for (size_t i = 0; i < yt.size(); ++i) {
    int y = int(std::lround(py(yt[i])));
    img.fill_rect(left, y, right - left, 1, kGrid);
    img.fill_rect(left - 4, y, 4, 1, kAxis);
    draw_text(img, left - 7 - text_width(y_names[i]), y - 3, y_names[i], colors::text);
  }
  for (double t : xt) {
    int x = int(std::lround(px(t)));
    img.fill_rect(x, top, 1, bottom - top, kGrid);
    img.fill_rect(x, bottom, 1, 4, kAxis);
    std::string name = format_number(t);
    draw_text(img, x - text_width(name) / 2, bottom + 7, name, colors::text);
  }
  img.stroke_rect(left, top, right - left + 1, bottom - top + 1, kAxis);
  if (!o.title.empty()) {
    std::string title = fit_text(o.title, o.width - 16, 2);
    draw_text(img, (o.width - text_width(title, 2)) / 2, 10, title, colors::text, 2);
  }
  if (!o.y_label.empty()) draw_text(img, 8, top - 14, fit_text(o.y_label, o.width - 16, 1), colors::text);
  if (!o.x_label.empty()) {
    std::string xl = fit_text(o.x_label, o.width - 16, 1);
    draw_text(img, (left + right - text_width(xl)) / 2, o.height - 14, xl, colors::text);
  }

  // Series, clipped to the plot area by drawing into a sub-image.
  Image area = img.crop(left + 1, top + 1, right - left - 1, bottom - top - 1);
  const float ox = float(left + 1), oy = float(top + 1);
  for (size_t k = 0; k < series.size(); ++k) {
    const Series& s = series[k];
    const Rgb color = s.color.value_or(series_color(int(k)));
    bool have_prev = false;
    float x0 = 0, y0 = 0;
    for (size_t i = 0; i < s.xs.size(); ++i) {
      if (!plottable(s.xs[i], s.ys[i], o.log_y)) {
        have_prev = false;
        continue;
      }
      float x1 = px(s.xs[i]) - ox, y1 = py(o.log_y ? std::log10(s.ys[i]) : s.ys[i]) - oy;
      bool isolated = !have_prev && (i + 1 >= s.xs.size() || !plottable(s.xs[i + 1], s.ys[i + 1], o.log_y));
      if (have_prev) draw_line(area, x0, y0, x1, y1, color, o.line_width);
      if (isolated) draw_line(area, x1, y1, x1, y1, color, o.line_width + 2.0f);
      x0 = x1;
      y0 = y1;
      have_prev = true;
    }
  }
  img.blit(area, left + 1, top + 1);

  // Legend: top-right corner of the plot area.
  std::vector<size_t> named;
  int name_w = 0;
  for (size_t k = 0; k < series.size(); ++k)
    if (!series[k].name.empty()) {
      named.push_back(k);
      name_w = std::max(name_w, text_width(series[k].name));
    }
  if (!named.empty()) {
    const int row_h = 13, swatch = 18;
    const int w = std::min(swatch + 6 + name_w + 12, right - left - 8);
    const int h = int(named.size()) * row_h + 8;
    const int lx = right - w - 6, ly = top + 6;
    img.blend_rect(lx, ly, w, h, colors::white, 0.88f);
    img.stroke_rect(lx, ly, w, h, kGrid);
    for (size_t r = 0; r < named.size(); ++r) {
      const Series& s = series[named[r]];
      const Rgb color = s.color.value_or(series_color(int(named[r])));
      const int cy = ly + 4 + int(r) * row_h + row_h / 2;
      draw_line(img, float(lx + 6), cy + 0.5f, float(lx + 6 + swatch), cy + 0.5f, color, o.line_width);
      draw_text(img, lx + 6 + swatch + 6, cy - 3, fit_text(s.name, w - swatch - 18, 1), colors::text);
    }
  }
  return img;
}

}  // namespace hoi::render
