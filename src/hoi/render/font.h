// A built-in 5x7 bitmap font (printable ASCII, with a descender row: 5x8 cells) for panel labels,
// titles and plot ticks, so pictures carry their own captions without a font library.
#pragma once
#include <array>
#include <cstdint>
#include <string>
#include <string_view>

#include "hoi/render/image.h"

namespace hoi::render {

constexpr int kGlyphWidth = 5;
constexpr int kGlyphHeight = 8;   // 7 rows above the baseline + 1 descender row
constexpr int kGlyphAdvance = 6;  // glyph width + one column of spacing

// Rows of the glyph for `c`, top first; bit 4 is the leftmost column. Characters outside
// printable ASCII map to '?'.
const std::array<uint8_t, kGlyphHeight>& glyph(char c);

// Width and height in pixels of `text` drawn at integer `scale`.
int text_width(std::string_view text, int scale = 1);
inline int text_height(int scale = 1) { return kGlyphHeight * scale; }

// Draws `text` with its top-left corner at (x, y); each font pixel is a scale x scale block.
void draw_text(Image& image, int x, int y, std::string_view text, Rgb color, int scale = 1);

// `text`, or its longest prefix followed by "..", that fits in max_width pixels at `scale`.
std::string fit_text(std::string_view text, int max_width, int scale = 1);

}  // namespace hoi::render
