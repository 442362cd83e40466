// PNG files for filmstrips and plots: libpng when the build found it, else a small built-in
// encoder (uncompressed deflate), so pictures can be written on machines without libpng.
#pragma once
#include <cstdint>
#include <string>
#include <vector>

#include "hoi/render/image.h"

namespace hoi::render {

// Writes `image` to `path` atomically (temporary file + rename); throws hoi::Error naming the
// path when it cannot be written.
void write_png(const std::string& path, const Image& image);

// PNG bytes of `image`: libpng's compressed encoding when available, else encode_png_stored.
std::vector<uint8_t> encode_png(const Image& image);

// Dependency-free PNG encoding: 8-bit RGB, filter 0, zlib stream of stored (uncompressed) blocks.
std::vector<uint8_t> encode_png_stored(const Image& image);

// True when the build links libpng, which read_png needs.
bool have_libpng();

// Reads any PNG as RGB8 (alpha is composited onto white). Needs libpng; throws hoi::Error
// naming the path when the file is missing or not a PNG, or when built without libpng.
Image read_png(const std::string& path);
Image decode_png(const std::vector<uint8_t>& bytes, const std::string& what);

}  // namespace hoi::render
