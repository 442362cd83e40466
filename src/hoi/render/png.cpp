// PNG encoding and decoding: libpng's simplified API when HOIGPT_HAVE_PNG, plus the built-in
// stored-deflate encoder (CRC-32 and Adler-32 written out here) for builds without it.
#include "hoi/render/png.h"

#include <array>
#include <cstring>
#include <fstream>
#include <iterator>

#ifdef HOIGPT_HAVE_PNG
#include <png.h>
#endif

#include "hoi/core/error.h"
#include "hoi/core/files.h"

namespace hoi::render {
namespace {

const std::array<uint32_t, 256>& crc_table() {
  static const std::array<uint32_t, 256> table = [] {
    std::array<uint32_t, 256> t{};
    for (uint32_t n = 0; n < 256; ++n) {
      uint32_t c = n;
      for (int k = 0; k < 8; ++k) c = (c & 1) ? 0xEDB88320u ^ (c >> 1) : c >> 1;
      t[n] = c;
    }
    return t;
  }();
  return table;
}

uint32_t crc32(const uint8_t* data, size_t n, uint32_t crc = 0) {
  crc = ~crc;
  for (size_t i = 0; i < n; ++i) crc = crc_table()[(crc ^ data[i]) & 0xFF] ^ (crc >> 8);
  return ~crc;
}

void put_u32_be(std::vector<uint8_t>& out, uint32_t v) {
  out.push_back(uint8_t(v >> 24));
  out.push_back(uint8_t(v >> 16));
  out.push_back(uint8_t(v >> 8));
  out.push_back(uint8_t(v));
}

void put_chunk(std::vector<uint8_t>& out, const char type[4], const std::vector<uint8_t>& data) {
  put_u32_be(out, uint32_t(data.size()));
  size_t start = out.size();
  out.insert(out.end(), type, type + 4);
  out.insert(out.end(), data.begin(), data.end());
  put_u32_be(out, crc32(out.data() + start, out.size() - start));
}

void check_image(const Image& image, const std::string& what) {
  check(image.width > 0 && image.height > 0 && image.pixels.size() == size_t(image.width) * size_t(image.height) * 3,
        what + ": the image is empty or its pixel buffer does not match " + std::to_string(image.width) + "x" +
            std::to_string(image.height) + "x3");
}

}  // namespace

std::vector<uint8_t> encode_png_stored(const Image& image) {
  check_image(image, "encode_png_stored");
  // Raw scanlines: a filter-type byte (0 = none) before each row.
  const size_t row = size_t(image.width) * 3;
  std::vector<uint8_t> raw;
  raw.reserve((row + 1) * image.height);
  for (int y = 0; y < image.height; ++y) {
    raw.push_back(0);
    raw.insert(raw.end(), image.pixels.begin() + y * row, image.pixels.begin() + (y + 1) * row);
  }
  // zlib stream: header (deflate, 32K window, no preset dictionary), stored blocks, Adler-32.
  std::vector<uint8_t> z = {0x78, 0x01};
  z.reserve(raw.size() + raw.size() / 65535 * 5 + 16);
  size_t pos = 0;
  do {
    size_t n = std::min<size_t>(65535, raw.size() - pos);
    bool last = pos + n == raw.size();
    z.push_back(last ? 1 : 0);
    z.push_back(uint8_t(n));
    z.push_back(uint8_t(n >> 8));
    z.push_back(uint8_t(~n));
    z.push_back(uint8_t(~n >> 8));
    z.insert(z.end(), raw.begin() + pos, raw.begin() + pos + n);
    pos += n;
  } while (pos < raw.size());
  uint32_t a = 1, b = 0;
  for (uint8_t v : raw) {
    a = (a + v) % 65521;
    b = (b + a) % 65521;
  }
  put_u32_be(z, (b << 16) | a);

  std::vector<uint8_t> out = {0x89, 'P', 'N', 'G', '\r', '\n', 0x1A, '\n'};
  std::vector<uint8_t> ihdr;
  put_u32_be(ihdr, uint32_t(image.width));
  put_u32_be(ihdr, uint32_t(image.height));
  ihdr.insert(ihdr.end(), {8, 2, 0, 0, 0});  // 8 bits, RGB, deflate, filter 0, no interlace
  put_chunk(out, "IHDR", ihdr);
  put_chunk(out, "IDAT", z);
  put_chunk(out, "IEND", {});
  return out;
}

#ifdef HOIGPT_HAVE_PNG

bool have_libpng() { return true; }

std::vector<uint8_t> encode_png(const Image& image) {
  check_image(image, "encode_png");
  png_image info;
  std::memset(&info, 0, sizeof(info));
  info.version = PNG_IMAGE_VERSION;
  info.width = png_uint_32(image.width);
  info.height = png_uint_32(image.height);
  info.format = PNG_FORMAT_RGB;
  png_alloc_size_t size = 0;
  if (!png_image_write_to_memory(&info, nullptr, &size, 0, image.pixels.data(), 0, nullptr))
    throw Error(std::string("encode_png: libpng failed: ") + info.message);
  std::vector<uint8_t> out(size);
  if (!png_image_write_to_memory(&info, out.data(), &size, 0, image.pixels.data(), 0, nullptr))
    throw Error(std::string("encode_png: libpng failed: ") + info.message);
  out.resize(size);
  return out;
}

Image decode_png(const std::vector<uint8_t>& bytes, const std::string& what) {
  png_image info;
  std::memset(&info, 0, sizeof(info));
  info.version = PNG_IMAGE_VERSION;
  if (!png_image_begin_read_from_memory(&info, bytes.data(), bytes.size()))
    throw Error("read_png: '" + what + "' is not a readable PNG (" + info.message + ")");
  info.format = PNG_FORMAT_RGB;
  if (info.width > 32768 || info.height > 32768) {
    png_image_free(&info);
    throw Error("read_png: '" + what + "' is " + std::to_string(info.width) + "x" + std::to_string(info.height) +
                ", larger than the 32768x32768 this reader takes");
  }
  Image image(int(info.width), int(info.height));
  png_color white{255, 255, 255};
  if (!png_image_finish_read(&info, &white, image.pixels.data(), 0, nullptr)) {
    std::string message = info.message;
    png_image_free(&info);
    throw Error("read_png: decoding '" + what + "' failed (" + message + ")");
  }
  return image;
}

#else

bool have_libpng() { return false; }

std::vector<uint8_t> encode_png(const Image& image) { return encode_png_stored(image); }

Image decode_png(const std::vector<uint8_t>&, const std::string& what) {
  throw Error("read_png: cannot read '" + what + "': this build has no libpng; install libpng-dev and re-run cmake");
}

#endif

Image read_png(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  check(bool(in), "read_png: cannot open '" + path + "'; check that the file exists");
  std::vector<uint8_t> bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  return decode_png(bytes, path);
}

void write_png(const std::string& path, const Image& image) {
  const auto bytes = encode_png(image);
  hoi::write_file_atomic(path, std::string(bytes.begin(), bytes.end()));
}

}  // namespace hoi::render
