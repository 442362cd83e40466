// An RGB8 picture and the few drawing primitives the renderers share (rectangles, blending,
// anti-aliased lines), so filmstrips, plots and labels all draw into one type.
#pragma once
#include <cstdint>
#include <vector>

namespace hoi::render {

struct Rgb {
  uint8_t r = 0, g = 0, b = 0;
  bool operator==(const Rgb& o) const { return r == o.r && g == o.g && b == o.b; }
  bool operator!=(const Rgb& o) const { return !(*this == o); }
};

// Colours the project's pictures agree on (sRGB).
namespace colors {
constexpr Rgb white{255, 255, 255};
constexpr Rgb black{0, 0, 0};
constexpr Rgb text{34, 38, 46};
constexpr Rgb left_hand{86, 140, 214};   // blue
constexpr Rgb right_hand{236, 138, 92};  // orange
constexpr Rgb object{132, 182, 110};     // green: the object, or its bottom part
constexpr Rgb object_top{196, 170, 92};  // ochre: an articulated object's top part
}  // namespace colors

// The i-th colour of a 10-colour qualitative palette (matplotlib's tab10), for plot series.
Rgb series_color(int i);

// sRGB 8-bit value <-> linear light in [0, 1] (shading and glTF colours are linear).
float srgb_to_linear(uint8_t v);
uint8_t linear_to_srgb(float c);

struct Image {
  int width = 0, height = 0;
  std::vector<uint8_t> pixels;  // [height, width, 3], top row first

  Image() = default;
  Image(int width, int height, Rgb fill = colors::white);

  bool contains(int x, int y) const { return x >= 0 && y >= 0 && x < width && y < height; }
  Rgb at(int x, int y) const;                    // throws hoi::Error outside the image
  void set(int x, int y, Rgb c);                 // ignores pixels outside the image
  void blend(int x, int y, Rgb c, float alpha);  // alpha in [0, 1]; ignores pixels outside
  void fill(Rgb c);
  void fill_rect(int x, int y, int w, int h, Rgb c);  // clipped to the image
  void blend_rect(int x, int y, int w, int h, Rgb c, float alpha);
  void stroke_rect(int x, int y, int w, int h, Rgb c);  // one-pixel outline
  void blit(const Image& src, int x, int y);            // clipped copy of src at (x, y)
  Image crop(int x, int y, int w, int h) const;         // throws unless inside the image
};

// Anti-aliased line of `width` pixels between pixel-space points (pixel centres at +0.5).
void draw_line(Image& image, float x0, float y0, float x1, float y1, Rgb color, float width = 1.5f);

}  // namespace hoi::render
