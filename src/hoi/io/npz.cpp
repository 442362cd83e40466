// The zip reading and writing behind npz.h: the end-of-central-directory record (and its zip64
// form), the central directory, local headers, stored and deflated members, CRC-32.
#include "hoi/io/npz.h"

#include <algorithm>
#include <cstring>
#include <set>

#include "hoi/core/error.h"
#include "hoi/core/files.h"
#include "hoi/io/npy.h"

#ifdef HOIGPT_HAVE_ZLIB
#include <zlib.h>
#endif

namespace hoi::io {
namespace {

constexpr uint32_t kEocdSig = 0x06054b50;
constexpr uint32_t kZip64EocdSig = 0x06064b50;
constexpr uint32_t kZip64LocatorSig = 0x07064b50;
constexpr uint32_t kCentralSig = 0x02014b50;
constexpr uint32_t kLocalSig = 0x04034b50;
constexpr uint64_t kMaxDeflateRatio = 1032;  // deflate's best case: 258 bytes from 2 bits

std::string in_quotes(const std::string& source) { return "'" + source + "'"; }

[[noreturn]] void fail(const std::string& source, const std::string& what) {
  throw Error(in_quotes(source) + ": " + what + " (the file is not a valid .npz; re-create or re-download it)");
}

uint32_t crc32_of(const std::string& data) {
  static uint32_t table[256];
  static bool ready = [] {
    for (uint32_t i = 0; i < 256; ++i) {
      uint32_t c = i;
      for (int k = 0; k < 8; ++k) c = (c & 1) ? 0xEDB88320u ^ (c >> 1) : c >> 1;
      table[i] = c;
    }
    return true;
  }();
  (void)ready;
  uint32_t c = 0xFFFFFFFFu;
  for (unsigned char b : data) c = table[(c ^ b) & 0xFF] ^ (c >> 8);
  return c ^ 0xFFFFFFFFu;
}

// Little-endian fields at checked offsets of the archive.
class Reader {
 public:
  Reader(const std::string& b, const std::string& source) : b_(b), source_(source) {}
  void need(uint64_t off, uint64_t n, const char* what) const {
    if (off > b_.size() || n > b_.size() - off)
      fail(source_, std::string(what) + " at byte " + std::to_string(off) + " runs past the end of the file (" +
                        std::to_string(b_.size()) + " bytes): truncated?");
  }
  uint64_t le(uint64_t off, int n) const {
    uint64_t v = 0;
    for (int i = n - 1; i >= 0; --i) v = (v << 8) | static_cast<unsigned char>(b_[off + i]);
    return v;
  }
  uint16_t u16(uint64_t off) const { return static_cast<uint16_t>(le(off, 2)); }
  uint32_t u32(uint64_t off) const { return static_cast<uint32_t>(le(off, 4)); }
  uint64_t u64(uint64_t off) const { return le(off, 8); }

 private:
  const std::string& b_;
  const std::string& source_;
};

struct Member {
  std::string name;
  uint16_t method = 0;
  uint16_t flags = 0;
  uint32_t crc = 0;
  uint64_t csize = 0;
  uint64_t usize = 0;
  uint64_t offset = 0;
};

// Inflates into a buffer grown as output arrives, so a directory that lies about the size
// costs no more memory than the data really holds.
std::string inflate_raw(const std::string& in, uint64_t usize, const std::string& where) {
#ifdef HOIGPT_HAVE_ZLIB
  constexpr uint64_t kChunk = uint64_t(64) << 20;
  std::string out;
  z_stream z{};
  if (inflateInit2(&z, -15) != Z_OK) throw Error(where + ": zlib could not start inflating");
  z.next_in = reinterpret_cast<Bytef*>(const_cast<char*>(in.data()));
  z.avail_in = static_cast<uInt>(in.size());
  int rc = Z_OK;
  while (rc == Z_OK) {
    uint64_t have = out.size();
    if (have == usize) {  // room for one more byte shows a member longer than its directory says
      out.resize(have + 1);
    } else {
      out.resize(have + std::min(kChunk, usize - have));
    }
    z.next_out = reinterpret_cast<Bytef*>(&out[have]);
    z.avail_out = static_cast<uInt>(out.size() - have);
    rc = inflate(&z, Z_NO_FLUSH);
    out.resize(z.total_out);
    if (rc == Z_BUF_ERROR && z.avail_in == 0) break;
    if (out.size() > usize) break;
  }
  inflateEnd(&z);
  if (rc != Z_STREAM_END || out.size() != usize)
    throw Error(where + ": the deflated data is corrupt (" +
                (rc == Z_STREAM_END || out.size() > usize
                     ? "inflates to " + std::string(out.size() > usize ? "more than " : "") +
                           std::to_string(out.size()) + " bytes, not " + std::to_string(usize)
                     : std::string("zlib error ") + std::to_string(rc)) +
                "; re-create or re-download the file)");
  return out;
#else
  (void)in;
  (void)usize;
  throw Error(where +
              ": is deflated (np.savez_compressed) and hoigpt was built without zlib; install zlib1g-dev and "
              "rebuild (stored members of np.savez files are read without it)");
#endif
}

std::string deflate_raw(const std::string& in) {
#ifdef HOIGPT_HAVE_ZLIB
  z_stream z{};
  if (deflateInit2(&z, 6, Z_DEFLATED, -15, 8, Z_DEFAULT_STRATEGY) != Z_OK)
    throw Error(".npz: zlib could not start deflating");
  std::string out(deflateBound(&z, static_cast<uLong>(in.size())), '\0');
  z.next_in = reinterpret_cast<Bytef*>(const_cast<char*>(in.data()));
  z.avail_in = static_cast<uInt>(in.size());
  z.next_out = reinterpret_cast<Bytef*>(out.data());
  z.avail_out = static_cast<uInt>(out.size());
  int rc = deflate(&z, Z_FINISH);
  out.resize(z.total_out);
  deflateEnd(&z);
  if (rc != Z_STREAM_END) throw Error(".npz: zlib failed to deflate a member");
  return out;
#else
  (void)in;
  throw Error(
      ".npz: writing a compressed archive needs zlib; install zlib1g-dev and rebuild, or write it uncompressed");
#endif
}

// zip64 extra field (id 1): the 64-bit values of the fields set to all ones, in order.
void apply_zip64(const Reader& r, uint64_t extra, uint64_t extra_len, Member& m, bool usize64, bool csize64,
                 bool offset64, const std::string& source) {
  uint64_t p = extra, end = extra + extra_len;
  while (p + 4 <= end) {
    uint16_t id = r.u16(p);
    uint16_t len = r.u16(p + 2);
    if (p + 4 + len > end) fail(source, "member '" + m.name + "' has a malformed extra field");
    if (id == 1) {
      uint64_t q = p + 4, qend = p + 4 + len;
      auto take = [&](uint64_t& field) {
        if (q + 8 > qend) fail(source, "member '" + m.name + "' has a short zip64 extra field");
        field = r.u64(q);
        q += 8;
      };
      if (usize64) take(m.usize);
      if (csize64) take(m.csize);
      if (offset64) take(m.offset);
      return;
    }
    p += 4 + len;
  }
  if (usize64 || csize64 || offset64) fail(source, "member '" + m.name + "' needs a zip64 extra field and has none");
}

std::string member_bytes(const std::string& b, const Reader& r, const Member& m, const std::string& source) {
  const std::string where = in_quotes(source + "/" + m.name);
  if (m.flags & 1)
    throw Error(where + ": is encrypted, which hoigpt does not read (re-create the archive without a password)");
  r.need(m.offset, 30, "a local file header");
  if (r.u32(m.offset) != kLocalSig)
    fail(source, "member '" + m.name + "' has no local file header at byte " + std::to_string(m.offset));
  uint64_t data = m.offset + 30 + r.u16(m.offset + 26) + r.u16(m.offset + 28);
  r.need(data, m.csize, ("the data of member '" + m.name + "'").c_str());
  std::string raw = b.substr(data, m.csize);
  std::string out;
  if (m.method == 0) {
    if (m.csize != m.usize) fail(source, "stored member '" + m.name + "' has different sizes in the directory");
    out = std::move(raw);
  } else if (m.method == 8) {
    if (m.usize > m.csize * kMaxDeflateRatio + 1024)
      fail(source, "member '" + m.name + "' claims " + std::to_string(m.usize) + " bytes from " +
                       std::to_string(m.csize) + " deflated ones, more than deflate can give");
    out = inflate_raw(raw, m.usize, where);
  } else {
    throw Error(where + ": uses zip compression method " + std::to_string(m.method) +
                ", not stored (0) or deflate (8); re-create it with np.savez or np.savez_compressed");
  }
  if (crc32_of(out) != m.crc)
    throw Error(where + ": CRC-32 mismatch (the member is corrupt; re-create or re-download the file)");
  return out;
}

void put(std::string& out, uint64_t v, int n) {
  for (int i = 0; i < n; ++i) out.push_back(static_cast<char>((v >> (8 * i)) & 0xFF));
}

}  // namespace

bool npz_deflate_available() {
#ifdef HOIGPT_HAVE_ZLIB
  return true;
#else
  return false;
#endif
}

bool NpzFile::has(const std::string& name) const {
  for (const auto& a : arrays)
    if (a.first == name) return true;
  return false;
}

const PyValue& NpzFile::at(const std::string& name) const {
  for (const auto& a : arrays)
    if (a.first == name) return a.second;
  std::string names;
  for (const auto& a : arrays) names += (names.empty() ? "" : ", ") + a.first;
  throw Error(in_quotes(source) + ": has no array '" + name +
              "' (it has: " + (names.empty() ? std::string("none") : names) + ")");
}

std::vector<std::string> NpzFile::names() const {
  std::vector<std::string> out;
  for (const auto& a : arrays) out.push_back(a.first);
  return out;
}

NpzFile parse_npz(const std::string& b, const std::string& source) {
  Reader r(b, source);
  if (b.size() < 22) fail(source, "is shorter than a zip end record (" + std::to_string(b.size()) + " bytes)");
  uint64_t eocd = b.size() - 22;
  const uint64_t lowest = b.size() > 22 + 0xFFFF ? b.size() - 22 - 0xFFFF : 0;
  while (r.u32(eocd) != kEocdSig) {
    if (eocd == lowest) fail(source, "has no zip end-of-central-directory record (not a zip file, or truncated)");
    --eocd;
  }
  uint64_t count = r.u16(eocd + 10);
  uint64_t cd_size = r.u32(eocd + 12);
  uint64_t cd_offset = r.u32(eocd + 16);
  if (r.u16(eocd + 4) != 0 || r.u16(eocd + 6) != 0) fail(source, "is a multi-disk zip archive");
  if (count == 0xFFFF || cd_size == 0xFFFFFFFF || cd_offset == 0xFFFFFFFF) {
    if (eocd < 20 || r.u32(eocd - 20) != kZip64LocatorSig)
      fail(source, "needs a zip64 end record locator and has none");
    uint64_t z = r.u64(eocd - 20 + 8);
    r.need(z, 56, "the zip64 end record");
    if (r.u32(z) != kZip64EocdSig) fail(source, "has no zip64 end record where its locator points");
    count = r.u64(z + 32);
    cd_size = r.u64(z + 40);
    cd_offset = r.u64(z + 48);
  }
  r.need(cd_offset, cd_size, "the central directory");
  if (count > cd_size / 46)
    fail(source, "claims " + std::to_string(count) + " members in a " + std::to_string(cd_size) + "-byte directory");

  NpzFile out;
  out.source = source;
  std::set<uint64_t> offsets;
  uint64_t p = cd_offset;
  for (uint64_t i = 0; i < count; ++i) {
    r.need(p, 46, "a central directory entry");
    if (r.u32(p) != kCentralSig) fail(source, "central directory entry " + std::to_string(i) + " is corrupt");
    Member m;
    m.flags = r.u16(p + 8);
    m.method = r.u16(p + 10);
    m.crc = r.u32(p + 16);
    m.csize = r.u32(p + 20);
    m.usize = r.u32(p + 24);
    uint64_t name_len = r.u16(p + 28), extra_len = r.u16(p + 30), comment_len = r.u16(p + 32);
    m.offset = r.u32(p + 42);
    r.need(p + 46, name_len + extra_len + comment_len, "a central directory entry");
    m.name = b.substr(p + 46, name_len);
    apply_zip64(r, p + 46 + name_len, extra_len, m, m.usize == 0xFFFFFFFF, m.csize == 0xFFFFFFFF,
                m.offset == 0xFFFFFFFF, source);
    p += 46 + name_len + extra_len + comment_len;
    if (m.name.size() < 4 || m.name.compare(m.name.size() - 4, 4, ".npy") != 0) {
      out.other_members.push_back(m.name);
      continue;
    }
    // Each member's data once: entries that share a local header would inflate it again and again.
    if (!offsets.insert(m.offset).second)
      fail(source, "two directory entries point at the same member (at byte " + std::to_string(m.offset) + ")");
    std::string bytes = member_bytes(b, r, m, source);
    out.arrays.emplace_back(m.name.substr(0, m.name.size() - 4), parse_npy(bytes, source + "/" + m.name));
  }
  return out;
}

NpzFile load_npz(const std::string& path) { return parse_npz(read_file(path), path); }

std::string serialize_npz(const std::vector<std::pair<std::string, PyValue>>& arrays, bool compress) {
  std::string out, central;
  for (const auto& [name, value] : arrays) {
    const std::string file = name + ".npy";
    const std::string data =
        value.kind() == PyValue::Kind::Array ? serialize_npy(value.tensor()) : serialize_npy_object(value);
    const std::string packed = compress ? deflate_raw(data) : data;
    if (data.size() >= 0xFFFFFFFFull || packed.size() >= 0xFFFFFFFFull || out.size() >= 0xFFFFFFFFull ||
        file.size() > 0xFFFF)
      throw Error(".npz: member '" + file + "' is 4 GiB or more (or starts past 4 GiB); split the data across files");
    const uint32_t crc = crc32_of(data);
    const uint16_t method = compress ? 8 : 0;
    const uint64_t offset = out.size();
    // The fields the local and the central header share, from "version needed" to the extra
    // field's length: version 20, no flags, time 00:00 1980-01-01, no extra field.
    auto put_entry = [&](std::string& to) {
      put(to, 20, 2);
      put(to, 0, 2);
      put(to, method, 2);
      put(to, 0, 2);
      put(to, 0x21, 2);
      put(to, crc, 4);
      put(to, packed.size(), 4);
      put(to, data.size(), 4);
      put(to, file.size(), 2);
      put(to, 0, 2);
    };
    put(out, kLocalSig, 4);
    put_entry(out);
    out += file;
    out += packed;
    put(central, kCentralSig, 4);
    put(central, 0x0314, 2);  // made by: Unix, 2.0
    put_entry(central);
    put(central, 0, 2);
    put(central, 0, 2);
    put(central, 0, 2);
    put(central, 0x81A40000u, 4);
    put(central, offset, 4);
    central += file;
  }
  if (arrays.size() >= 0xFFFF || out.size() >= 0xFFFFFFFFull)
    throw Error(".npz: more than 65534 members or 4 GiB in all; split the data across files");
  const uint64_t cd_offset = out.size();
  out += central;
  put(out, kEocdSig, 4);
  put(out, 0, 2);
  put(out, 0, 2);
  put(out, arrays.size(), 2);
  put(out, arrays.size(), 2);
  put(out, central.size(), 4);
  put(out, cd_offset, 4);
  put(out, 0, 2);
  return out;
}

void save_npz(const std::string& path, const std::vector<std::pair<std::string, PyValue>>& arrays, bool compress) {
  write_file_atomic(path, serialize_npz(arrays, compress));
}

}  // namespace hoi::io
