// Safetensors round trips and rejection of truncated, corrupt and oversized files.
#include <gtest/gtest.h>
#include <torch/torch.h>

#include <filesystem>

#include "hoi/core/error.h"
#include "hoi/core/files.h"
#include "hoi/core/parallel.h"
#include "hoi/io/safetensors.h"
#include "test_support.h"

namespace fs = std::filesystem;
using hoi::io::load_safetensors;
using hoi::io::parse_safetensors;
using hoi::io::SafetensorsFile;
using hoi::io::save_safetensors;
using hoi::io::serialize_safetensors;

using hoi::test_support::message_of;

namespace {

std::string temp_path(const std::string& name) { return (hoi::test_support::scratch_root("io") / name).string(); }

std::string with_header(const std::string& header, const std::string& data) {
  std::string out;
  uint64_t n = header.size();
  for (int i = 0; i < 8; ++i) out.push_back(static_cast<char>((n >> (8 * i)) & 0xff));
  return out + header + data;
}

}  // namespace

TEST(Safetensors, RoundTripEveryDtype) {
  torch::manual_seed(3);
  std::map<std::string, torch::Tensor> in = {
      {"f32", torch::randn({3, 4})},
      {"f16", torch::randn({5}).to(torch::kFloat16)},
      {"bf16", torch::randn({2, 2}).to(torch::kBFloat16)},
      {"i64", torch::arange(0, 7, torch::kInt64).reshape({7, 1})},
      {"i32", torch::tensor({-1, 2, 3}, torch::kInt32)},
      {"u8", torch::tensor({0, 255, 17}, torch::kUInt8)},
      {"scalar", torch::tensor(2.5f)},
      {"empty", torch::zeros({0, 3})},
  };
  std::string path = temp_path("round.safetensors");
  save_safetensors(path, in, {{"kind", "test"}, {"fps", "20"}});
  auto out = load_safetensors(path);
  ASSERT_EQ(out.tensors.size(), in.size());
  for (const auto& [name, t] : in) {
    const auto& r = out.at(name);
    EXPECT_EQ(r.scalar_type(), t.scalar_type()) << name;
    EXPECT_EQ(r.sizes(), t.sizes()) << name;
    EXPECT_TRUE(torch::equal(r, t)) << name;
  }
  EXPECT_EQ(out.metadata.at("kind"), "test");
  EXPECT_EQ(out.metadata.at("fps"), "20");
}

TEST(Safetensors, NonContiguousInputSavedAsItsValues) {
  auto t = torch::arange(12, torch::kFloat32).reshape({3, 4}).t();
  auto out = parse_safetensors(serialize_safetensors({{"t", t}}), "mem");
  EXPECT_TRUE(torch::equal(out.at("t"), t));
}

TEST(Safetensors, HeaderIsEightByteAligned) {
  std::string bytes = serialize_safetensors({{"a", torch::ones({3})}});
  uint64_t n = 0;
  for (int i = 7; i >= 0; --i) n = (n << 8) | static_cast<unsigned char>(bytes[i]);
  EXPECT_EQ((8 + n) % 8, 0u);
  EXPECT_EQ(bytes.size(), 8 + n + 12);
}

TEST(Safetensors, TruncatedFileRejectedWithItsName) {
  std::string bytes = serialize_safetensors({{"weights", torch::randn({64})}});
  std::string path = temp_path("truncated.safetensors");
  hoi::write_file_atomic(path, bytes.substr(0, bytes.size() - 10));
  std::string msg = message_of([&] { load_safetensors(path); });
  EXPECT_NE(msg.find("truncated.safetensors"), std::string::npos) << msg;
  EXPECT_NE(msg.find("weights"), std::string::npos) << msg;
  EXPECT_NE(msg.find("truncated"), std::string::npos) << msg;
}

TEST(Safetensors, ShortAndOversizedHeadersRejected) {
  EXPECT_NE(message_of([] { parse_safetensors("abc", "tiny"); }).find("8-byte"), std::string::npos);
  std::string huge(8, '\0');
  huge[5] = 0x7f;  // header length ~ 5e11 bytes
  EXPECT_NE(message_of([&] { parse_safetensors(huge + "{}", "huge"); }).find("100 MB"), std::string::npos);
  std::string past = with_header("{}", "");
  past[0] = 50;  // claims a 50-byte header in a 10-byte file
  EXPECT_NE(message_of([&] { parse_safetensors(past, "past"); }).find("past the end"), std::string::npos);
}

TEST(Safetensors, CorruptHeadersRejected) {
  EXPECT_NE(message_of([] { parse_safetensors(with_header("{not json", ""), "c"); }).find("not valid JSON"),
            std::string::npos);
  EXPECT_NE(message_of([] { parse_safetensors(with_header("[1,2]", ""), "c"); }).find("not a JSON object"),
            std::string::npos);
  std::string bad_dtype = R"({"x":{"dtype":"F8","shape":[1],"data_offsets":[0,1]}})";
  EXPECT_NE(message_of([&] { parse_safetensors(with_header(bad_dtype, "a"), "c"); }).find("unsupported dtype 'F8'"),
            std::string::npos);
  std::string bad_size = R"({"x":{"dtype":"F32","shape":[2],"data_offsets":[0,4]}})";
  EXPECT_NE(message_of([&] { parse_safetensors(with_header(bad_size, "abcd"), "c"); }).find("8 bytes expected"),
            std::string::npos);
  std::string neg = R"({"x":{"dtype":"F32","shape":[-1],"data_offsets":[0,4]}})";
  EXPECT_NE(message_of([&] { parse_safetensors(with_header(neg, "abcd"), "c"); }).find("negative"), std::string::npos);
  std::string overlap =
      R"({"x":{"dtype":"U8","shape":[4],"data_offsets":[0,4]},"y":{"dtype":"U8","shape":[4],"data_offsets":[2,6]}})";
  EXPECT_NE(message_of([&] { parse_safetensors(with_header(overlap, "abcdef"), "c"); }).find("overlap"),
            std::string::npos);
  std::string meta = R"({"__metadata__":{"a":1}})";
  EXPECT_NE(message_of([&] { parse_safetensors(with_header(meta, ""), "c"); }).find("not a string"), std::string::npos);
  // A mangled header's bytes never reach the message raw: they are quoted as \xNN.
  for (const std::string& mangled :
       {std::string("{\"x\xff\xfe\x01\":{\"dtype\":\"F8\",\"shape\":[1],\"data_offsets\":[0,1]}}"),
        std::string("{\x80\x81\x00\x1b[31m") + std::string(2000, '\xee')}) {
    const auto msg = message_of([&] { parse_safetensors(with_header(mangled, "a"), "c"); });
    ASSERT_FALSE(msg.empty());
    for (unsigned char ch : msg) EXPECT_TRUE(ch >= 0x20 && ch < 0x7f) << "byte " << int(ch) << " in: " << msg;
    EXPECT_LT(msg.size(), 700u);
  }
}

TEST(Safetensors, MissingTensorAndMissingFileNamed) {
  auto f = parse_safetensors(serialize_safetensors({{"a", torch::ones({1})}}), "mem");
  std::string msg = message_of([&] { f.at("b", "model.safetensors"); });
  EXPECT_NE(msg.find("'b'"), std::string::npos);
  EXPECT_NE(msg.find("has: a"), std::string::npos);
  EXPECT_NE(message_of([] { load_safetensors("/nonexistent/x.safetensors"); }).find("/nonexistent/x.safetensors"),
            std::string::npos);
}

TEST(Safetensors, AtomicWriteLeavesNoTempFiles) {
  std::string path = temp_path("atomic.safetensors");
  save_safetensors(path, {{"a", torch::ones({2})}});
  save_safetensors(path, {{"a", torch::zeros({2})}});
  int others = 0;
  for (const auto& e : fs::directory_iterator(fs::path(path).parent_path()))
    if (e.path().string().find("atomic.safetensors.tmp") != std::string::npos) ++others;
  EXPECT_EQ(others, 0);
  EXPECT_TRUE(torch::equal(load_safetensors(path).at("a"), torch::zeros({2})));
}

// A folder is written whole or not at all; "out/" names "out"; a failure leaves nothing behind.
TEST(Files, FolderWrittenWholeOrNotAtAll) {
  const fs::path dir = temp_path("whole_folder");
  fs::remove_all(dir);
  hoi::write_folder_atomic(dir.string() + "/", [](const std::string& partial) {
    EXPECT_EQ(fs::path(partial).filename().string(), "whole_folder.partial");
    hoi::write_file_atomic(partial + "/a.txt", "a");
  });
  EXPECT_EQ(hoi::read_file((dir / "a.txt").string()), "a");
  EXPECT_FALSE(fs::exists(dir.string() + ".partial"));

  const fs::path failed = temp_path("failed_folder");
  fs::remove_all(failed);
  const auto msg = message_of([&] {
    hoi::write_folder_atomic(failed.string(), [](const std::string& partial) {
      hoi::write_file_atomic(partial + "/a.txt", "a");
      throw hoi::Error("stopped half-way");
    });
  });
  EXPECT_NE(msg.find("stopped half-way"), std::string::npos) << msg;
  EXPECT_FALSE(fs::exists(failed));
  EXPECT_FALSE(fs::exists(failed.string() + ".partial"));
  EXPECT_NE(message_of([] { hoi::write_folder_atomic("", [](const std::string&) {}); }).find("names no folder"),
            std::string::npos);
}

// The worker pool runs OpenBLAS with one thread while it works and gives the caller's count back.
TEST(Parallel, ComputeThreadsGoToTheBlasPoolWhereThereIsOne) {
  const int blas = hoi::set_blas_threads(0);  // 0: read only
  const int intra_op = at::get_num_threads();
  hoi::set_compute_threads(2);
  EXPECT_EQ(hoi::compute_threads(), 2);
  if (blas > 0) {  // OpenBLAS (Debian's libtorch): its pool takes the threads, LibTorch's stays at one
    EXPECT_EQ(hoi::set_blas_threads(0), 2);
    EXPECT_EQ(at::get_num_threads(), 1);
  } else {
    EXPECT_EQ(at::get_num_threads(), 2);
  }
  hoi::set_compute_threads(0);  // no-op
  EXPECT_EQ(hoi::compute_threads(), 2);
  at::set_num_threads(intra_op);
  if (blas > 0) hoi::set_blas_threads(blas);
}

TEST(Parallel, WorkersRunBlasSingleThreadedAndRestoreIt) {
  const int before = hoi::set_blas_threads(0);  // 0: only asks
  if (before == 0) GTEST_SKIP() << "this LibTorch's BLAS is not OpenBLAS";
  hoi::set_blas_threads(2);
  const int pool = hoi::set_blas_threads(0);  // 2 unless this OpenBLAS was built for one thread
  std::vector<int> inside(4, -1);
  hoi::parallel_for_each(inside.size(), 2, [&](size_t i) { inside[i] = hoi::set_blas_threads(0); });
  for (int n : inside) EXPECT_EQ(n, 1);
  EXPECT_EQ(hoi::set_blas_threads(before), pool);
  EXPECT_EQ(hoi::set_blas_threads(0), before);
}

// The tokenizer's convolution scope moves the caller's threads to LibTorch's pool and back.
TEST(Parallel, ConvolutionThreadsMoveTheThreadsToTheIntraOpPoolForTheScope) {
  const int before = hoi::set_blas_threads(0);
  if (before == 0) GTEST_SKIP() << "this LibTorch's BLAS is not OpenBLAS";
  const int intra_op = at::get_num_threads();
  hoi::set_compute_threads(2);
  const int pool = hoi::set_blas_threads(0);  // 2 unless this OpenBLAS was built for one thread
  {
    hoi::ConvolutionThreads scope;
    EXPECT_EQ(at::get_num_threads(), pool);
    EXPECT_EQ(hoi::set_blas_threads(0), 1);
    {
      hoi::ConvolutionThreads nested;  // inside the scope the count stays
      EXPECT_EQ(at::get_num_threads(), pool);
      EXPECT_EQ(hoi::set_blas_threads(0), 1);
    }
    EXPECT_EQ(at::get_num_threads(), pool);
    EXPECT_EQ(hoi::set_blas_threads(0), 1);
  }
  EXPECT_EQ(at::get_num_threads(), 1);
  EXPECT_EQ(hoi::set_blas_threads(0), pool);
  at::set_num_threads(intra_op);
  hoi::set_blas_threads(before);
}

TEST(Safetensors, MetadataAccessorsNameTheKeyAndTheFix) {
  SafetensorsFile f;
  f.metadata = {{"steps", "120"}, {"name", "tok"}, {"bad", "12x"}};
  EXPECT_EQ(f.meta("name", "m.safetensors"), "tok");
  EXPECT_EQ(f.meta_int("steps", "m.safetensors"), 120);
  auto msg = message_of([&] { f.meta("gone", "m.safetensors", "; rebuild it"); });
  EXPECT_NE(msg.find("'m.safetensors': metadata 'gone' is missing; rebuild it"), std::string::npos) << msg;
  msg = message_of([&] { f.meta_int("bad", "m.safetensors"); });
  EXPECT_NE(msg.find("metadata 'bad' is '12x', not an integer"), std::string::npos) << msg;
  EXPECT_NE(message_of([&] { f.meta_int("name", "m.safetensors"); }).find("not an integer"), std::string::npos);
}
