// Pixel access and the drawing primitives of image.h.
#include "hoi/render/image.h"

#include <algorithm>
#include <cmath>
#include <string>

#include "hoi/core/error.h"

namespace hoi::render {

Rgb series_color(int i) {
  static const Rgb palette[10] = {{31, 119, 180}, {255, 127, 14},  {44, 160, 44},   {214, 39, 40},  {148, 103, 189},
                                  {140, 86, 75},  {227, 119, 194}, {127, 127, 127}, {188, 189, 34}, {23, 190, 207}};
  return palette[((i % 10) + 10) % 10];
}

float srgb_to_linear(uint8_t v) {
  float c = v / 255.0f;
  return c <= 0.04045f ? c / 12.92f : std::pow((c + 0.055f) / 1.055f, 2.4f);
}

uint8_t linear_to_srgb(float c) {
  c = std::clamp(c, 0.0f, 1.0f);
  float s = c <= 0.0031308f ? 12.92f * c : 1.055f * std::pow(c, 1.0f / 2.4f) - 0.055f;
  return uint8_t(std::lround(s * 255.0f));
}

Image::Image(int w, int h, Rgb fill_color) : width(w), height(h) {
  check(w > 0 && h > 0 && w <= 32768 && h <= 32768, "Image: size " + std::to_string(w) + "x" + std::to_string(h) +
                                                        " is invalid; width and height must be in [1, 32768]");
  pixels.resize(size_t(w) * size_t(h) * 3);
  fill(fill_color);
}

Rgb Image::at(int x, int y) const {
  if (!contains(x, y))
    throw Error("Image::at: pixel (" + std::to_string(x) + ", " + std::to_string(y) + ") is outside the " +
                std::to_string(width) + "x" + std::to_string(height) + " image");
  const uint8_t* p = &pixels[(size_t(y) * width + x) * 3];
  return {p[0], p[1], p[2]};
}

void Image::set(int x, int y, Rgb c) {
  if (!contains(x, y)) return;
  uint8_t* p = &pixels[(size_t(y) * width + x) * 3];
  p[0] = c.r;
  p[1] = c.g;
  p[2] = c.b;
}

void Image::blend(int x, int y, Rgb c, float alpha) {
  if (!contains(x, y) || !(alpha > 0)) return;
  alpha = std::min(alpha, 1.0f);
  uint8_t* p = &pixels[(size_t(y) * width + x) * 3];
  const uint8_t src[3] = {c.r, c.g, c.b};
  for (int k = 0; k < 3; ++k) p[k] = uint8_t(std::lround(p[k] + (src[k] - p[k]) * alpha));
}

void Image::fill(Rgb c) {
  for (size_t i = 0; i < pixels.size(); i += 3) {
    pixels[i] = c.r;
    pixels[i + 1] = c.g;
    pixels[i + 2] = c.b;
  }
}

void Image::fill_rect(int x, int y, int w, int h, Rgb c) {
  for (int yy = std::max(y, 0); yy < std::min(y + h, height); ++yy)
    for (int xx = std::max(x, 0); xx < std::min(x + w, width); ++xx) set(xx, yy, c);
}

void Image::blend_rect(int x, int y, int w, int h, Rgb c, float alpha) {
  for (int yy = std::max(y, 0); yy < std::min(y + h, height); ++yy)
    for (int xx = std::max(x, 0); xx < std::min(x + w, width); ++xx) blend(xx, yy, c, alpha);
}

void Image::stroke_rect(int x, int y, int w, int h, Rgb c) {
  fill_rect(x, y, w, 1, c);
  fill_rect(x, y + h - 1, w, 1, c);
  fill_rect(x, y, 1, h, c);
  fill_rect(x + w - 1, y, 1, h, c);
}

void Image::blit(const Image& src, int x, int y) {
  for (int sy = 0; sy < src.height; ++sy) {
    int dy = y + sy;
    if (dy < 0 || dy >= height) continue;
    for (int sx = 0; sx < src.width; ++sx) {
      int dx = x + sx;
      if (dx < 0 || dx >= width) continue;
      const uint8_t* s = &src.pixels[(size_t(sy) * src.width + sx) * 3];
      uint8_t* d = &pixels[(size_t(dy) * width + dx) * 3];
      d[0] = s[0];
      d[1] = s[1];
      d[2] = s[2];
    }
  }
}

Image Image::crop(int x, int y, int w, int h) const {
  check(w > 0 && h > 0 && x >= 0 && y >= 0 && x + w <= width && y + h <= height,
        "Image::crop: rectangle (" + std::to_string(x) + ", " + std::to_string(y) + ", " + std::to_string(w) + ", " +
            std::to_string(h) + ") is not inside the " + std::to_string(width) + "x" + std::to_string(height) +
            " image");
  Image out(w, h);
  for (int r = 0; r < h; ++r)
    std::copy_n(&pixels[(size_t(y + r) * width + x) * 3], size_t(w) * 3, &out.pixels[size_t(r) * w * 3]);
  return out;
}

void draw_line(Image& image, float x0, float y0, float x1, float y1, Rgb color, float width) {
  // Coverage from the distance of each pixel centre to the segment: a 1-pixel soft edge.
  const float hw = 0.5f * width;
  const float pad = hw + 1.0f;
  int xa = int(std::floor(std::min(x0, x1) - pad)), xb = int(std::ceil(std::max(x0, x1) + pad));
  int ya = int(std::floor(std::min(y0, y1) - pad)), yb = int(std::ceil(std::max(y0, y1) + pad));
  xa = std::max(xa, 0);
  ya = std::max(ya, 0);
  xb = std::min(xb, image.width - 1);
  yb = std::min(yb, image.height - 1);
  const float dx = x1 - x0, dy = y1 - y0, len2 = dx * dx + dy * dy;
  for (int y = ya; y <= yb; ++y) {
    for (int x = xa; x <= xb; ++x) {
      float px = x + 0.5f - x0, py = y + 0.5f - y0;
      float t = len2 > 0 ? std::clamp((px * dx + py * dy) / len2, 0.0f, 1.0f) : 0.0f;
      float ex = px - t * dx, ey = py - t * dy;
      float coverage = std::clamp(hw + 0.5f - std::sqrt(ex * ex + ey * ey), 0.0f, 1.0f);
      if (coverage > 0) image.blend(x, y, color, coverage);
    }
  }
}

}  // namespace hoi::render
