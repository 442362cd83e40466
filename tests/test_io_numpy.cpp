// The readers of the releases' numpy and pickle files (npy.h, npz.h, pickle.h) on fixtures real
// numpy wrote (tests/fixtures/numpy/make_fixtures.py), the writers round-tripping, hostile
// pickles refused without their side effect, and mutated fixtures that only ever throw hoi::Error.
#include <ATen/ATen.h>
#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include <cstdlib>
#include <filesystem>
#include <random>

#include "hoi/core/error.h"
#include "hoi/core/files.h"
#include "hoi/io/npy.h"
#include "hoi/io/npz.h"
#include "hoi/io/pickle.h"
#include "test_support.h"

namespace fs = std::filesystem;
using hoi::io::PyValue;
using hoi::test_support::message_of;
using Kind = hoi::io::PyValue::Kind;

namespace {

std::string fixture(const std::string& name) { return std::string(HOIGPT_TEST_SOURCE_DIR) + "/fixtures/numpy/" + name; }

std::string scratch(const std::string& name) { return (hoi::test_support::scratch_root("io_numpy") / name).string(); }

const nlohmann::json& expected() {
  static const nlohmann::json j = nlohmann::json::parse(hoi::read_file(fixture("expected.json")));
  return j;
}

// make_fixtures.py's grid(count, scale, offset) cast to float32, as [count].
at::Tensor grid(int64_t count, double scale, double offset = 0.0) {
  return (at::arange(count, at::kDouble) * scale + offset).to(at::kFloat);
}

// A byte string literal, NULs included.
template <size_t N>
std::string raw(const char (&s)[N]) {
  return std::string(s, N - 1);
}

bool contains(const std::string& text, const std::string& part) { return text.find(part) != std::string::npos; }

// The C-order values of `t` against a JSON list: integers exactly as int64, floats exactly as double.
void expect_values(const at::Tensor& t, const nlohmann::json& values, const std::string& what) {
  ASSERT_EQ(t.numel(), static_cast<int64_t>(values.size())) << what;
  at::Tensor flat = t.reshape({-1});
  if (at::isFloatingType(t.scalar_type())) {
    at::Tensor d = flat.to(at::kDouble).contiguous();
    for (size_t i = 0; i < values.size(); ++i)
      EXPECT_EQ(d.data_ptr<double>()[i], values[i].get<double>()) << what << " [" << i << "]";
  } else {
    at::Tensor d = flat.to(at::kLong).contiguous();
    for (size_t i = 0; i < values.size(); ++i)
      EXPECT_EQ(d.data_ptr<int64_t>()[i], values[i].get<int64_t>()) << what << " [" << i << "]";
  }
}

void expect_float_tensor(const PyValue& v, std::vector<int64_t> shape, const at::Tensor& values) {
  ASSERT_EQ(v.kind(), Kind::Array) << v.path();
  EXPECT_EQ(v.dtype(), "<f4") << v.path();
  EXPECT_EQ(v.tensor().scalar_type(), at::kFloat) << v.path();
  EXPECT_EQ(v.tensor().sizes().vec(), shape) << v.path();
  EXPECT_TRUE(at::equal(v.tensor().reshape({-1}), values)) << v.path();
}

}  // namespace

// Fixtures numpy deflated (np.savez_compressed) need zlib; a build without it must say so.
#define SKIP_WITHOUT_DEFLATE(file)                                          \
  if (!hoi::io::npz_deflate_available()) {                                  \
    std::string msg = message_of([] { hoi::io::load_npz(fixture(file)); }); \
    EXPECT_TRUE(contains(msg, "zlib1g-dev")) << msg;                        \
    GTEST_SKIP() << "built without zlib";                                   \
  }

// ---- .npy ----------------------------------------------------------------------------------------

TEST(Npy, EveryDtypeAndByteOrder) {
  SKIP_WITHOUT_DEFLATE("dtypes.npz");
  auto npz = hoi::io::load_npz(fixture("dtypes.npz"));
  const std::map<std::string, c10::ScalarType> types = {{"b1", at::kBool},  {"i1", at::kChar},  {"u1", at::kByte},
                                                        {"i2", at::kShort}, {"u2", at::kLong},  {"i4", at::kInt},
                                                        {"u4", at::kLong},  {"i8", at::kLong},  {"u8", at::kLong},
                                                        {"f2", at::kHalf},  {"f4", at::kFloat}, {"f8", at::kDouble}};
  int checked = 0;
  for (const auto& [name, e] : expected()["dtypes"].items()) {
    const PyValue& v = npz.at(name);
    ASSERT_EQ(v.kind(), Kind::Array) << name;
    EXPECT_EQ(v.dtype(), e["descr"].get<std::string>()) << name;
    EXPECT_EQ(v.tensor().sizes().vec(), e["shape"].get<std::vector<int64_t>>()) << name;
    EXPECT_TRUE(v.tensor().is_contiguous()) << name;
    EXPECT_EQ(v.tensor().scalar_type(), types.at(e["descr"].get<std::string>().substr(1))) << name;
    expect_values(v.tensor(), e["values"], name);
    ++checked;
  }
  EXPECT_EQ(checked, 24);
  EXPECT_EQ(npz.at("scalar_i8").as_int(), 42);
  EXPECT_EQ(npz.at("text").as_str(), "größe");
  const PyValue& names = npz.at("names");
  ASSERT_EQ(names.kind(), Kind::List);
  EXPECT_EQ(names.item(0).as_bytes(), "ab");
  EXPECT_EQ(names.item(1).as_bytes(), "c");
}

TEST(Npy, NativeAndNotApplicableByteOrders) {
  at::Tensor t = at::arange(-3, 3, at::kInt).reshape({2, 3});
  std::string bytes = hoi::io::serialize_npy(t);
  std::string native = bytes, na = bytes;
  native.replace(native.find("'<i4'"), 5, "'=i4'");
  na.replace(na.find("'<i4'"), 5, "'|i4'");
  for (const auto* b : {&native, &na}) {
    PyValue v = hoi::io::parse_npy(*b, "native.npy");
    EXPECT_TRUE(at::equal(v.tensor(), t));
  }
}

TEST(Npy, FortranOrderAndHeaderVersions) {
  PyValue f = hoi::io::load_npy(fixture("fortran_f4.npy"));
  EXPECT_TRUE(f.tensor().is_contiguous());
  EXPECT_EQ(f.tensor().sizes().vec(), expected()["fortran_f4"]["shape"].get<std::vector<int64_t>>());
  expect_values(f.tensor(), expected()["fortran_f4"]["values"], "fortran_f4");
  for (const char* name : {"header_v2", "header_v3"}) {
    auto h = hoi::io::parse_npy_header(hoi::read_file(fixture(std::string(name) + ".npy")), name);
    EXPECT_EQ(h.version, name[8] - '0');
    at::Tensor t = hoi::io::load_npy_tensor(fixture(std::string(name) + ".npy"));
    EXPECT_EQ(t.sizes().vec(), expected()[name]["shape"].get<std::vector<int64_t>>());
    expect_values(t, expected()[name]["values"], name);
  }
}

TEST(Npy, Uint64BeyondInt64IsRefused) {
  std::string msg = message_of([] { hoi::io::load_npy(fixture("u8_overflow.npy")); });
  EXPECT_TRUE(contains(msg, "u8_overflow.npy")) << msg;
  EXPECT_TRUE(contains(msg, "18446744073709551615")) << msg;
}

TEST(Npy, ArcticManoDictAndObjectPoses) {
  const std::string path = fixture("s01_box_grab_01.mano.npy");
  PyValue mano = hoi::io::load_npy(path);
  ASSERT_TRUE(mano.is_dict());
  EXPECT_EQ(mano.keys(), (std::vector<std::string>{"right", "left"}));
  for (const auto& [side, offset] : std::vector<std::pair<std::string, double>>{{"right", 0.0}, {"left", 1.0}}) {
    const PyValue& h = mano.at(side);
    expect_float_tensor(h.at("rot"), {2, 3}, grid(6, 0.01, offset));
    expect_float_tensor(h.at("pose"), {2, 45}, grid(90, 0.001, offset));
    expect_float_tensor(h.at("trans"), {2, 3}, grid(6, 0.1, offset));
    expect_float_tensor(h.at("shape"), {10}, grid(10, -0.05, offset));
    expect_float_tensor(h.at("fitting_err"), {2}, grid(2, 0.002));
  }
  // errors name the file and the key path, and what there is instead
  std::string msg = message_of([&] { mano.at("right").at("betas"); });
  EXPECT_TRUE(contains(msg, "s01_box_grab_01.mano.npy")) << msg;
  EXPECT_TRUE(contains(msg, "['right']")) << msg;
  EXPECT_TRUE(contains(msg, "has no key 'betas'")) << msg;
  EXPECT_TRUE(contains(msg, "pose")) << msg;
  msg = message_of([&] { mano.at("right").at("pose").as_str(); });
  EXPECT_TRUE(contains(msg, "['right']['pose']: is a numpy array, not a str")) << msg;
  msg = message_of([&] { mano.at("left").tensor(); });
  EXPECT_TRUE(contains(msg, "['left']: is a dict, not a numpy array")) << msg;

  at::Tensor obj = hoi::io::load_npy_tensor(fixture("s01_box_grab_01.object.npy"));
  EXPECT_EQ(obj.sizes().vec(), (std::vector<int64_t>{2, 7}));
  EXPECT_TRUE(at::equal(obj.reshape({-1}), grid(14, 0.125, -1.0)));
  msg = message_of([&] { hoi::io::load_npy_tensor(path); });
  EXPECT_TRUE(contains(msg, "holds a dict, not a numeric array")) << msg;
}

TEST(Npy, TruncatedOrCorruptFilesNameTheFile) {
  const std::string bytes = hoi::read_file(fixture("s01_box_grab_01.mano.npy"));
  for (size_t n : {size_t(0), size_t(5), size_t(40), size_t(130), bytes.size() / 2, bytes.size() - 1}) {
    std::string msg = message_of([&] { hoi::io::parse_npy(bytes.substr(0, n), "cut.mano.npy"); });
    EXPECT_TRUE(contains(msg, "'cut.mano.npy'")) << n << ": " << msg;
  }
  const std::string obj = hoi::read_file(fixture("s01_box_grab_01.object.npy"));
  std::string msg = message_of([&] { hoi::io::parse_npy(obj.substr(0, obj.size() - 4), "cut.object.npy"); });
  EXPECT_TRUE(contains(msg, "'cut.object.npy'") && contains(msg, "truncated")) << msg;
  std::string complex_header = hoi::io::serialize_npy(at::zeros({2}, at::kFloat));
  complex_header.replace(complex_header.find("'<f4'"), 5, "'<c8'");
  msg = message_of([&] { hoi::io::parse_npy(complex_header, "c.npy"); });
  EXPECT_TRUE(contains(msg, "'c.npy'") && contains(msg, "complex")) << msg;
}

// An .npy v1.0 file with header dict `dict` and `data` after it.
std::string npy_bytes(const std::string& dict, const std::string& data) {
  std::string h = dict;
  while ((10 + h.size() + 1) % 64 != 0) h += ' ';
  h += '\n';
  return std::string("\x93NUMPY\x01\x00", 8) + char(h.size() & 0xFF) + char(h.size() >> 8) + h + data;
}

TEST(Npy, AbsurdShapesAreRefusedQuickly) {
  const std::vector<std::pair<std::string, std::string>> cases = {
      {"{'descr': '<U1', 'fortran_order': False, 'shape': (1000000000000, 0), }", "nested lists"},
      {"{'descr': '<U0', 'fortran_order': False, 'shape': (1000000000000,), }", "empty"},
      {"{'descr': '<f4', 'fortran_order': False, 'shape': (4611686018427387904, 4), }", "overflows"},
      {"{'descr': '<f8', 'fortran_order': True, 'shape': (1000, 1000), }", "truncated"},
      {"{'descr': [('x', '<f4')], 'fortran_order': False, 'shape': (1,), }", "structured"},
      {"{'descr': '<f4', 'shape': (1,), }", "lacks"},
  };
  for (const auto& [dict, part] : cases) {
    std::string msg =
        message_of([&, d = dict] { hoi::io::parse_npy(npy_bytes(d, std::string(16, '\0')), "absurd.npy"); });
    EXPECT_TRUE(contains(msg, "'absurd.npy'") && contains(msg, part)) << part << ": " << msg;
  }
  PyValue empty =
      hoi::io::parse_npy(npy_bytes("{'descr': '<U3', 'fortran_order': False, 'shape': (2, 0), }", ""), "e.npy");
  ASSERT_EQ(empty.size(), 2u);
  EXPECT_EQ(empty.item(1).size(), 0u);
}

TEST(Npy, WriterRoundTripsEveryDtype) {
  at::manual_seed(27);
  std::vector<at::Tensor> tensors = {
      at::rand({3, 4}) > 0.5,
      at::randint(0, 255, {5}, at::kByte),
      at::randint(-128, 127, {2, 2}, at::kChar),
      at::randint(-30000, 30000, {3}, at::kShort),
      at::randint(-100000, 100000, {2, 3}, at::kInt),
      at::randint(-1000000, 1000000, {4}, at::kLong),
      at::randn({3}).to(at::kHalf),
      at::randn({2, 3, 4}),
      at::randn({5}, at::kDouble),
      at::tensor(2.5f),
      at::zeros({0, 3}),
      at::randn({3, 4}).t(),  // not contiguous: written in C order
  };
  for (const auto& t : tensors) {
    PyValue v = hoi::io::parse_npy(hoi::io::serialize_npy(t), "round.npy");
    EXPECT_EQ(v.tensor().scalar_type(), t.scalar_type());
    EXPECT_EQ(v.tensor().sizes(), t.sizes());
    EXPECT_TRUE(at::equal(v.tensor(), t));
  }
  EXPECT_EQ(hoi::io::serialize_npy(at::zeros({2, 3})).size() % 64, 24u);  // 64-aligned header + 24 data bytes
  std::string path = scratch("saved.npy");
  hoi::io::save_npy(path, at::arange(6, at::kFloat));
  EXPECT_TRUE(at::equal(hoi::io::load_npy_tensor(path), at::arange(6, at::kFloat)));
  std::string msg = message_of([] { hoi::io::serialize_npy(at::zeros({2}, at::kBFloat16)); });
  EXPECT_TRUE(contains(msg, "float32")) << msg;
}

TEST(Npy, ObjectWriterRoundTripsArcticLayout) {
  PyValue mano = PyValue::dict();
  for (const auto& side : {"right", "left"}) {
    PyValue h = PyValue::dict();
    h.set("rot", PyValue::array(grid(6, 0.01).reshape({2, 3})));
    h.set("pose", PyValue::array(grid(90, 0.001).reshape({2, 45})));
    h.set("trans", PyValue::array(grid(6, 0.1).reshape({2, 3})));
    h.set("shape", PyValue::array(grid(10, -0.05)));
    h.set("fitting_err", PyValue::array(grid(2, 0.002)));
    mano.set(side, h);
  }
  std::string path = scratch("written.mano.npy");
  hoi::io::save_npy_object(path, mano);
  PyValue back = hoi::io::load_npy(path);
  EXPECT_EQ(back.keys(), (std::vector<std::string>{"right", "left"}));
  expect_float_tensor(back.at("left").at("pose"), {2, 45}, grid(90, 0.001));
  expect_float_tensor(back.at("right").at("shape"), {10}, grid(10, -0.05));
  EXPECT_TRUE(contains(back.at("right").at("rot").path(), "written.mano.npy'['right']['rot']"));
}

// ---- .npz ----------------------------------------------------------------------------------------

TEST(Npz, GrabLikeArchiveOfDicts) {
  SKIP_WITHOUT_DEFLATE("s1_mug_drink_1.npz");
  auto npz = hoi::io::load_npz(fixture("s1_mug_drink_1.npz"));
  EXPECT_EQ(npz.names(), (std::vector<std::string>{"gender", "sbj_id", "obj_name", "framerate", "n_frames", "body",
                                                   "rhand", "contact"}));
  EXPECT_EQ(npz.at("gender").as_str(), "male");
  EXPECT_EQ(npz.at("obj_name").as_str(), "mug");
  EXPECT_EQ(npz.at("n_frames").as_int(), 2);
  EXPECT_EQ(npz.at("framerate").as_float(), 120.0);
  const PyValue& body = npz.at("body");
  expect_float_tensor(body.at("params").at("transl"), {2, 3}, grid(6, 0.2));
  expect_float_tensor(body.at("params").at("global_orient"), {2, 3}, grid(6, -0.1));
  EXPECT_EQ(body.at("vtemp").as_str(), "tools/subject_meshes/male/s1.ply");
  expect_float_tensor(npz.at("rhand").at("params").at("fullpose"), {2, 45}, grid(90, 0.01));
  const PyValue& contact = npz.at("contact").at("object");
  EXPECT_EQ(contact.tensor().scalar_type(), at::kInt);
  expect_values(contact.tensor(), expected()["grab"]["contact"], "contact");
  std::string msg = message_of([&] { npz.at("lhand"); });
  EXPECT_TRUE(contains(msg, "s1_mug_drink_1.npz") && contains(msg, "no array 'lhand'") && contains(msg, "rhand"))
      << msg;
  msg = message_of([&] { npz.at("body").at("params").at("fullpose"); });
  EXPECT_TRUE(contains(msg, "s1_mug_drink_1.npz/body.npy'['params']: has no key 'fullpose'")) << msg;
}

TEST(Npz, StoredAndZip64Archives) {
  SKIP_WITHOUT_DEFLATE("zip64.npz");
  for (const char* name : {"stored.npz", "zip64.npz"}) {
    auto npz = hoi::io::load_npz(fixture(name));
    ASSERT_EQ(npz.names(), (std::vector<std::string>{"a", "b"})) << name;
    EXPECT_TRUE(at::equal(npz.at("a").tensor(), at::tensor({1.0f, 2.0f, 3.0f}))) << name;
    EXPECT_TRUE(at::equal(npz.at("b").tensor(), at::arange(4, at::kLong))) << name;
  }
}

TEST(Npz, WriterRoundTripsStoredAndDeflated) {
  std::vector<std::pair<std::string, PyValue>> arrays;
  arrays.emplace_back("poses", PyValue::array(at::randn({4, 7})));
  arrays.emplace_back("mask", PyValue::array(at::rand({5}) > 0.5));
  PyValue body = PyValue::dict();
  body.set("transl", PyValue::array(grid(6, 0.5).reshape({2, 3})));
  body.set("gender", PyValue::str("female"));
  arrays.emplace_back("body", body);
  for (bool compress : {false, true}) {
    if (compress && !hoi::io::npz_deflate_available()) {
      std::string msg = message_of([&] { hoi::io::serialize_npz(arrays, true); });
      EXPECT_TRUE(contains(msg, "zlib1g-dev")) << msg;
      continue;
    }
    std::string path = scratch(compress ? "deflated.npz" : "stored.npz");
    hoi::io::save_npz(path, arrays, compress);
    auto back = hoi::io::load_npz(path);
    ASSERT_EQ(back.names(), (std::vector<std::string>{"poses", "mask", "body"}));
    EXPECT_TRUE(at::equal(back.at("poses").tensor(), arrays[0].second.tensor()));
    EXPECT_TRUE(at::equal(back.at("mask").tensor(), arrays[1].second.tensor()));
    expect_float_tensor(back.at("body").at("transl"), {2, 3}, grid(6, 0.5));
    EXPECT_EQ(back.at("body").at("gender").as_str(), "female");
  }
}

TEST(Npz, CrcMismatchAndTruncationAreRefused) {
  std::vector<std::pair<std::string, PyValue>> arrays = {{"a", PyValue::array(at::tensor({1.5f, 2.5f}))}};
  std::string bytes = hoi::io::serialize_npz(arrays, false);
  size_t at1_5 = bytes.find(std::string("\x00\x00\xc0\x3f", 4));
  ASSERT_NE(at1_5, std::string::npos);
  bytes[at1_5 + 3] = 0x40;
  std::string msg = message_of([&] { hoi::io::parse_npz(bytes, "flipped.npz"); });
  EXPECT_TRUE(contains(msg, "flipped.npz/a.npy") && contains(msg, "CRC-32 mismatch")) << msg;

  const std::string grab = hoi::read_file(fixture("s1_mug_drink_1.npz"));
  for (size_t n : {size_t(0), size_t(10), grab.size() / 2, grab.size() - 1}) {
    msg = message_of([&] { hoi::io::parse_npz(grab.substr(0, n), "cut.npz"); });
    EXPECT_TRUE(contains(msg, "'cut.npz")) << n << ": " << msg;
  }
  if (hoi::io::npz_deflate_available()) {
    std::string corrupt = grab;
    corrupt[200] = static_cast<char>(corrupt[200] ^ 0x5a);
    msg = message_of([&] { hoi::io::parse_npz(corrupt, "corrupt.npz"); });
    EXPECT_TRUE(contains(msg, "corrupt.npz/")) << msg;
  }
}

// ---- pickles -------------------------------------------------------------------------------------

TEST(Pickle, PlainDataInEveryProtocol) {
  const auto& e = expected()["pickle"];
  for (int proto : {0, 2, 4, 5}) {
    SCOPED_TRACE("protocol " + std::to_string(proto));
    PyValue d = hoi::io::load_pickle(fixture("data_p" + std::to_string(proto) + ".pkl"));
    ASSERT_TRUE(d.is_dict());
    EXPECT_EQ(d.at("name").as_str(), "grab sequence");
    EXPECT_EQ(d.at("unicode").as_str(), "größe ✋");
    EXPECT_EQ(d.at("bytes").as_bytes(), std::string("\x00\x01\xff", 3));
    EXPECT_EQ(d.at("empty_bytes").as_bytes(), "");
    EXPECT_EQ(d.at("int").as_int(), 7);
    EXPECT_EQ(d.at("negative").as_int(), e["negative"].get<int64_t>());
    EXPECT_EQ(d.at("big").as_int(), e["big"].get<int64_t>());
    EXPECT_EQ(d.at("minus_big").as_int(), e["minus_big"].get<int64_t>());
    EXPECT_EQ(d.at("float").as_float(), e["float"].get<double>());
    EXPECT_TRUE(d.at("none").is_none());
    EXPECT_TRUE(d.at("yes").as_bool());
    EXPECT_FALSE(d.at("no").as_bool());
    const PyValue& list = d.at("list");
    ASSERT_EQ(list.kind(), Kind::List);
    ASSERT_EQ(list.size(), 4u);
    EXPECT_EQ(list.item(0).as_int(), 1);
    EXPECT_EQ(list.item(1).as_float(), 2.5);
    EXPECT_EQ(list.item(2).as_str(), "three");
    EXPECT_EQ(list.item(3).item(1).item(0).as_int(), 5);
    EXPECT_EQ(d.at("tuple").kind(), Kind::Tuple);
    EXPECT_EQ(d.at("tuple").item(2).item(0).as_int(), 3);
    EXPECT_EQ(d.at("pair").size(), 2u);
    EXPECT_EQ(d.at("triple").item(2).as_int(), 3);
    EXPECT_EQ(d.at("set").item(0).as_int(), 3);
    EXPECT_EQ(d.at(int64_t{7}).as_str(), "int key");
    EXPECT_EQ(d.at("f32").tensor().sizes().vec(), (std::vector<int64_t>{2, 2}));
    expect_values(d.at("f32").tensor(), e["f32"], "f32");
    EXPECT_EQ(d.at("be_f8").dtype(), ">f8");
    expect_values(d.at("be_f8").tensor(), e["be_f8"], "be_f8");
    EXPECT_EQ(d.at("fortran_i4").tensor().sizes().vec(), (std::vector<int64_t>{2, 3}));
    expect_values(d.at("fortran_i4").tensor(), e["fortran_i4"], "fortran_i4");
    EXPECT_TRUE(at::equal(d.at("bool").tensor(), at::tensor({1, 0, 1}).to(at::kBool)));
    EXPECT_TRUE(at::equal(d.at("u2").tensor(), at::tensor({int64_t{0}, int64_t{65535}})));
    EXPECT_TRUE(at::equal(d.at("f16").tensor(), at::tensor({0.5f, -1.0f}).to(at::kHalf)));
    EXPECT_EQ(d.at("scalar_f32").kind(), Kind::Scalar);
    EXPECT_EQ(d.at("scalar_f32").as_float(), 1.5);
    EXPECT_EQ(d.at("scalar_i64").as_int(), -9);
    const PyValue& shared = d.at("shared");  // the same list twice through the memo
    EXPECT_EQ(shared.item(0).seq_ptr(), shared.item(1).seq_ptr());
    EXPECT_EQ(shared.item(1).item(1).as_int(), 2);
  }
}

TEST(Pickle, HostileGlobalsAreRefusedAndNothingRuns) {
  const fs::path marker = fs::path(scratch("marker")).parent_path() / "pickle_ran";
  fs::remove(marker);
  ::setenv("HOIGPT_PICKLE_MARKER", marker.c_str(), 1);
  const std::vector<std::pair<std::string, std::string>> cases = {
      {"evil_global.pkl", "'os.system'"},   {"evil_stack_global.pkl", "'posix.system'"},
      {"evil_eval.pkl", "'builtins.eval'"}, {"evil_popen.pkl", "'subprocess.Popen'"},
      {"evil_object.npy", "'os.system'"},
  };
  for (const auto& [file, global] : cases) {
    std::string msg = message_of([&, f = file] {
      if (f.size() > 4 && f.substr(f.size() - 4) == ".npy")
        hoi::io::load_npy(fixture(f));
      else
        hoi::io::load_pickle(fixture(f));
    });
    EXPECT_TRUE(contains(msg, file)) << msg;
    EXPECT_TRUE(contains(msg, "refuses the global " + global)) << msg;
    EXPECT_TRUE(contains(msg, "never runs code")) << msg;
  }
  EXPECT_FALSE(fs::exists(marker));
  ::unsetenv("HOIGPT_PICKLE_MARKER");
}

TEST(Pickle, CorruptAndHostileStreamsThrowClearErrors) {
  auto msg_of = [](const std::string& bytes) { return message_of([&] { hoi::io::parse_pickle(bytes, "bad.pkl"); }); };
  const std::vector<std::pair<std::string, std::string>> cases = {
      {raw("(ios\nsystem\nS'x'\n."), "INST"},
      {raw("\x80\x02\x82\x01."), "extension registry"},
      {raw("\x80\x02P1\n."), "persistent"},
      {raw("\x80\x02\xff."), "unknown 0xff"},
      {raw("\x80\x02X\x05\x00\x00\x00"
           "ab"),
       "needs 5 more bytes but only 2 are left"},
      {raw("\x80\x02\x8d\x00\x00\x00\x00\x00\x00\x00\x10."), "more bytes"},
      {raw("\x80\x02"
           "a."),
       "stack underflow"},
      {raw("\x80\x02h\x05."), "memo has no entry 5"},
      {raw("\x80\x02]q\x00h\x00"
           "a."),
       "holds itself"},
      {raw("\x80\x02N"), "ends at byte 3 before STOP"},
      {raw("\x80\x09N."), "protocol 9"},
      {raw("\x80\x02"
           "c_codecs\nencode\nX\x01\x00\x00\x00xX\x05\x00\x00\x00utf-8\x86R."),
       "encoding 'utf-8'"},
      {raw("\x80\x02"
           "cnumpy\ndtype\nX\x02\x00\x00\x00"
           "f4\x85R."),
       "numpy dtype"},
      {raw("\x80\x02"
           "cnumpy\nndarray\n)\x81."),
       "NEWOBJ"},
      {std::string("\x80\x02N") + std::string(1000, '\x85') + ".", "deeper than 200"},
  };
  for (const auto& [bytes, part] : cases) {
    std::string msg = msg_of(bytes);
    EXPECT_TRUE(contains(msg, "'bad.pkl'")) << part << ": " << msg;
    EXPECT_TRUE(contains(msg, part)) << part << ": " << msg;
  }
  EXPECT_TRUE(contains(msg_of(raw("\x80\x02h\x05.")), "pickle byte 2, opcode BINGET"));
  // a million nested tuples dropped before STOP are freed without deep recursion
  PyValue v = hoi::io::parse_pickle(std::string("\x80\x02N") + std::string(1000000, '\x85') + "0N.", "deep.pkl");
  EXPECT_TRUE(v.is_none());
  // a DAG of 2^60 paths through 61 shared lists resolves in linear time
  std::string dag = raw("\x80\x02]q\x00");
  for (int i = 1; i <= 60; ++i) dag += std::string("(h") + char(i - 1) + "h" + char(i - 1) + "lq" + char(i);
  dag += ".";
  PyValue top = hoi::io::parse_pickle(dag, "dag.pkl");
  EXPECT_EQ(top.item(0).seq_ptr(), top.item(1).seq_ptr());
}

TEST(Pickle, WriterRoundTrips) {
  PyValue d = PyValue::dict();
  d.set("none", PyValue());
  d.set("t", PyValue::boolean(true));
  d.set("ints",
        PyValue::list({PyValue::integer(0), PyValue::integer(255), PyValue::integer(65535), PyValue::integer(-1),
                       PyValue::integer(int64_t(1) << 40), PyValue::integer(INT64_MIN), PyValue::integer(INT64_MAX)}));
  d.set("float", PyValue::real(-0.1));
  d.set("text", PyValue::str("größe"));
  d.set("raw", PyValue::bytes(std::string("\x00\xff\x80", 3)));
  d.set("tuple", PyValue::tuple({PyValue::integer(1), PyValue::integer(2), PyValue::integer(3), PyValue::integer(4)}));
  d.set(PyValue::integer(3), PyValue::str("three"));
  d.set("half", PyValue::array(at::tensor({0.5f, 2.0f}).to(at::kHalf)));
  d.set("mask", PyValue::array(at::tensor({1, 0}).to(at::kBool)));
  d.set("scalar", PyValue::scalar(at::tensor(2.5)));
  PyValue back = hoi::io::parse_pickle(hoi::io::serialize_pickle(d), "round.pkl");
  EXPECT_TRUE(back.at("none").is_none());
  EXPECT_TRUE(back.at("t").as_bool());
  const std::vector<int64_t> ints = {0, 255, 65535, -1, int64_t(1) << 40, INT64_MIN, INT64_MAX};
  for (size_t i = 0; i < ints.size(); ++i) EXPECT_EQ(back.at("ints").item(i).as_int(), ints[i]);
  EXPECT_EQ(back.at("float").as_float(), -0.1);
  EXPECT_EQ(back.at("text").as_str(), "größe");
  EXPECT_EQ(back.at("raw").as_bytes(), std::string("\x00\xff\x80", 3));
  EXPECT_EQ(back.at("tuple").kind(), Kind::Tuple);
  EXPECT_EQ(back.at("tuple").item(3).as_int(), 4);
  EXPECT_EQ(back.at(int64_t{3}).as_str(), "three");
  EXPECT_TRUE(at::equal(back.at("half").tensor(), d.at("half").tensor()));
  EXPECT_TRUE(at::equal(back.at("mask").tensor(), d.at("mask").tensor()));
  EXPECT_EQ(back.at("scalar").kind(), Kind::Scalar);
  EXPECT_EQ(back.at("scalar").as_float(), 2.5);
  std::string path = scratch("round.pkl");
  hoi::io::save_pickle(path, d);
  EXPECT_EQ(hoi::io::load_pickle(path).at("text").as_str(), "größe");
}

// What the writers produce loads in real numpy (skipped where neither /usr/bin/python3 nor the
// python3 on PATH has numpy).
TEST(Pickle, WrittenFilesLoadInNumpy) {
  const std::string python = hoi::test_support::python_with_numpy();
  if (python.empty()) GTEST_SKIP() << "no python3 with numpy";
  PyValue mano = PyValue::dict();
  PyValue right = PyValue::dict();
  right.set("pose", PyValue::array(grid(90, 0.001).reshape({2, 45})));
  right.set("fitting_err", PyValue::list({PyValue::real(0.5), PyValue::str("x")}));
  mano.set("right", right);
  const std::string dir = fs::path(scratch("py")).parent_path().string();
  hoi::io::save_npy_object(dir + "/w.mano.npy", mano);
  hoi::io::save_pickle(dir + "/w.pkl", mano);
  std::vector<std::pair<std::string, PyValue>> arrays = {{"a", PyValue::array(at::arange(6, at::kInt).reshape({2, 3}))},
                                                         {"body", mano}};
  hoi::io::save_npz(dir + "/w.npz", arrays, hoi::io::npz_deflate_available());
  const std::string script =
      "import numpy as np, pickle, sys\n"
      "d = sys.argv[1]\n"
      "m = np.load(d + '/w.mano.npy', allow_pickle=True).item()\n"
      "assert m['right']['pose'].shape == (2, 45) and m['right']['pose'].dtype == np.float32\n"
      "assert abs(float(m['right']['pose'][1, 44]) - 0.089) < 1e-6 and m['right']['fitting_err'] == [0.5, 'x']\n"
      "p = pickle.load(open(d + '/w.pkl', 'rb'))\n"
      "assert (p['right']['pose'] == m['right']['pose']).all()\n"
      "z = np.load(d + '/w.npz', allow_pickle=True)\n"
      "assert z['a'].tolist() == [[0, 1, 2], [3, 4, 5]] and z['body'].item()['right']['pose'].shape == (2, 45)\n";
  hoi::write_file_atomic(dir + "/check.py", script);
  EXPECT_EQ(std::system((python + " " + dir + "/check.py " + dir).c_str()), 0);
}

// ---- fuzzing -------------------------------------------------------------------------------------

TEST(NumpyFuzz, MutatedFixturesOnlyThrowHoiError) {
  const std::vector<std::string> files = {"s01_box_grab_01.mano.npy",
                                          "s01_box_grab_01.object.npy",
                                          "data_p0.pkl",
                                          "data_p2.pkl",
                                          "data_p4.pkl",
                                          "data_p5.pkl",
                                          "s1_mug_drink_1.npz",
                                          "stored.npz",
                                          "zip64.npz",
                                          "fortran_f4.npy"};
  std::mt19937 rng(27);
  int parsed = 0, refused = 0;
  for (const auto& file : files) {
    const std::string original = hoi::read_file(fixture(file));
    for (int k = 0; k < 60; ++k) {
      std::string b = original;
      int how = static_cast<int>(rng() % 3);
      if (how == 0) {
        b.resize(rng() % b.size());
      } else {
        int flips = how == 1 ? 1 : 1 + static_cast<int>(rng() % 8);
        for (int f = 0; f < flips; ++f) b[rng() % b.size()] = static_cast<char>(rng() & 0xFF);
      }
      try {
        if (file.size() > 4 && file.substr(file.size() - 4) == ".npz")
          hoi::io::parse_npz(b, file);
        else if (file.substr(file.size() - 4) == ".npy")
          hoi::io::parse_npy(b, file);
        else
          hoi::io::parse_pickle(b, file);
        ++parsed;
      } catch (const hoi::Error& e) {
        ++refused;
        EXPECT_TRUE(contains(e.what(), file)) << e.what();
      } catch (const std::exception& e) {
        ADD_FAILURE() << file << " mutation " << k << " threw a non-hoi exception: " << e.what();
      }
    }
  }
  EXPECT_EQ(parsed + refused, 600);
  EXPECT_GT(refused, 100);
}
