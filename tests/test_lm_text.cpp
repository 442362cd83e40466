// The LM's text tokenizer: a small unigram model trained on generated captions (committed as
// tests/fixtures/lm_text_captions, so the tests that only read it need no spm_train);
// our SentencePiece reader against spm_encode / spm_decode; T5's ids, extra ids counting down,
// round trips with HOI tokens and extra ids in text, added tokens, save → load, Hugging Face
// folders, and clear errors for bad files, ids and training input.
#include <gtest/gtest.h>

#include <unistd.h>

#include <algorithm>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <limits>
#include <nlohmann/json.hpp>
#include <sstream>

#include "hoi/core/files.h"
#include "hoi/io/safetensors.h"
#include "hoi/lm/sentencepiece_model.h"
#include "hoi/lm/text_tokenizer.h"
#include "test_support.h"

namespace fs = std::filesystem;
using hoi::lm::TextTokenizer;
using hoi::test_support::message_of;

namespace {

fs::path temp_root() { return fs::temp_directory_path() / ("hoigpt_test_lm_text_" + std::to_string(::getpid())); }

fs::path temp_dir(const std::string& name) {
  auto d = temp_root() / name;
  fs::remove_all(d);
  fs::create_directories(d);
  return d;
}

// Removes this process's temporary folders when the tests end.
struct RemoveTempRoot : ::testing::Environment {
  void TearDown() override { fs::remove_all(temp_root()); }
};
[[maybe_unused]] auto* const remove_temp_root = ::testing::AddGlobalTestEnvironment(new RemoveTempRoot);

void write(const fs::path& p, const std::string& s) { std::ofstream(p, std::ios::binary) << s; }

bool contains(const std::string& s, const std::string& part) { return s.find(part) != std::string::npos; }

bool have_program(const std::string& name) {
  return std::system(("command -v " + name + " >/dev/null 2>&1").c_str()) == 0;
}

// Training runs SentencePiece's spm_train (Debian package sentencepiece, installed by make setup).
#define REQUIRE_SPM_TRAIN() \
  if (!have_program("spm_train")) GTEST_SKIP() << "spm_train missing: run `make setup`"

// stdout of a shell command.
std::string run(const std::string& command) {
  std::string out;
  FILE* p = ::popen(command.c_str(), "r");
  if (!p) return out;
  char buf[4096];
  for (size_t n; (n = std::fread(buf, 1, sizeof buf, p)) > 0;) out.append(buf, n);
  ::pclose(p);
  return out;
}

std::vector<std::string> lines(const std::string& s) {
  std::vector<std::string> out;
  std::string line;
  for (char c : s) {
    if (c == '\n')
      out.push_back(line), line.clear();
    else
      line += c;
  }
  if (!line.empty()) out.push_back(line);
  return out;
}

constexpr int kVocab = 100;

// A few hundred caption-like lines, as the data engine writes them.
std::string captions() {
  const char* hands[] = {"The left hand", "The right hand", "Both hands", "A person", "Someone", "The other hand"};
  const char* verbs[] = {"picks up", "puts down", "rotates", "opens", "closes", "lifts", "pours from",  "passes",
                         "shakes",   "inspects",  "pushes",  "grabs", "turns",  "holds", "drinks from", "slides"};
  const char* objects[] = {"mug",      "box",    "bottle",  "laptop", "bowl",   "knife",     "phone",
                           "cup",      "teapot", "bunny",   "kettle", "jar",    "scissors",  "stapler",
                           "notebook", "camera", "glasses", "banana", "hammer", "flashlight"};
  const char* colors[] = {"red", "blue", "green", "small", "large", "wooden", "white", "black", "heavy", "empty"};
  const char* endings[] = {"slowly",  "carefully",        "and puts it back", "then lets go",     "on the table",
                           "quickly", "towards the body", "above the shelf",  "with a firm grip", "twice"};
  std::string out;
  for (int i = 0; i < 400; ++i)
    out += std::string(hands[i % 6]) + " " + verbs[(i / 6) % 16] + " the " + colors[(i * 3 + i / 40) % 10] + " " +
           objects[(i * 7 + i / 60) % 20] + " " + endings[(i * 3 + i / 20) % 10] + ", then " + verbs[(i * 5 + 1) % 16] +
           " it " + std::to_string(i % 10) + " times.\n";
  return out;
}

// The model every test reads: spm_train's unigram model of captions() with kVocab pieces and
// seed 0 (captions() written to captions.txt, then in its folder `hoigpt lm train-spm --input
// captions.txt --vocab 100 --out lm_text_captions`, the trainer spec's input path then removed),
// copied once per process so no test can change the committed files.
const fs::path& model_dir() {
  static const fs::path dir = [] {
    auto copy = temp_dir("shared") / "model";
    fs::copy(fs::path(HOIGPT_TEST_SOURCE_DIR) / "fixtures" / "lm_text_captions", copy, fs::copy_options::recursive);
    return copy;
  }();
  return dir;
}

TextTokenizer trained() { return TextTokenizer::load(model_dir().string()); }

const std::vector<std::string> kTexts = {
    "The left hand picks up the mug slowly, then rotates it 3 times.",
    "Both hands open the laptop on the table.",
    "Someone shakes the jar quickly.",
    "A person passes the teapot and puts it back.",
};

TEST(LmText, T5SpecialIdsAndNoBos) {
  auto t = trained();
  EXPECT_EQ(t.sp_size(), kVocab);
  EXPECT_EQ(t.size(), kVocab + 100);
  EXPECT_EQ(t.pad_id(), 0);
  EXPECT_EQ(t.eos_id(), 1);
  EXPECT_EQ(t.unk_id(), 2);
  EXPECT_EQ(t.id_to_token(0), "<pad>");
  EXPECT_EQ(t.id_to_token(1), "</s>");
  EXPECT_EQ(t.id_to_token(2), "<unk>");
  EXPECT_EQ(t.token_id("</s>"), 1);
  EXPECT_EQ(t.token_id("<pad>"), 0);
  EXPECT_FALSE(t.token_id("<s>").has_value()) << "T5 has no bos";
  for (const auto& text : kTexts) {
    auto ids = t.encode(text);
    ASSERT_GE(ids.size(), 2u);
    EXPECT_EQ(ids.back(), 1) << "eos ends the sequence";
    for (size_t i = 0; i + 1 < ids.size(); ++i) {
      EXPECT_GT(ids[i], 2) << "a special id inside plain text: " << text;
      EXPECT_LT(ids[i], t.sp_size());
    }
    EXPECT_EQ(t.encode(text, false), std::vector<int64_t>(ids.begin(), ids.end() - 1));
  }
}

TEST(LmText, ExtraIdsCountDownFromTheTop) {
  auto t = trained();
  EXPECT_EQ(t.extra_ids(), 100);
  EXPECT_EQ(t.extra_id(0), kVocab + 99);
  EXPECT_EQ(t.extra_id(0), t.size() - 1);
  EXPECT_EQ(t.extra_id(99), kVocab);
  EXPECT_EQ(t.id_to_token(t.extra_id(7)), "<extra_id_7>");
  EXPECT_EQ(t.token_id("<extra_id_7>"), kVocab + 92);
  EXPECT_EQ(t.encode("<extra_id_0>"), (std::vector<int64_t>{kVocab + 99, 1}));
  EXPECT_TRUE(contains(message_of([&] { t.extra_id(100); }), "has 100 extra ids"));
  EXPECT_FALSE(t.token_id("<extra_id_100>").has_value());
}

TEST(LmText, PlainTextRoundTrips) {
  auto t = trained();
  for (const auto& text : kTexts) EXPECT_EQ(t.decode(t.encode(text)), text);
  // Pieces are SentencePiece's, words starting with "▁".
  auto pieces = t.encode_pieces("the mug");
  ASSERT_GE(pieces.size(), 2u);
  EXPECT_EQ(pieces.front().rfind("\xe2\x96\x81", 0), 0u) << pieces.front();
  EXPECT_EQ(pieces.back(), "</s>");
  // A character never seen in training is unk, and decodes as SentencePiece's ⁇.
  auto ids = t.encode("the \xe2\x98\x83 mug", false);
  EXPECT_NE(std::find(ids.begin(), ids.end(), 2), ids.end());
  EXPECT_TRUE(contains(t.decode(ids), "\xe2\x81\x87"));
}

TEST(LmText, HoiTokensEncodeToSingleIds) {
  auto t = trained();
  auto hoi = TextTokenizer::hoi_tokens(512, 512);
  ASSERT_EQ(hoi.size(), 3u + 1024u);
  EXPECT_EQ(hoi[0], "<hoi>");
  EXPECT_EQ(hoi[2], "<hoi_mask>");
  EXPECT_EQ(hoi[3], "<hand_0>");
  EXPECT_EQ(hoi[3 + 512], "<obj_0>");
  EXPECT_EQ(t.add_tokens(hoi), 1027);
  const int64_t base = kVocab + 100;
  EXPECT_EQ(t.size(), base + 1027);
  EXPECT_EQ(t.token_id("<hoi>"), base);
  EXPECT_EQ(t.token_id("</hoi>"), base + 1);
  EXPECT_EQ(t.token_id("<hoi_mask>"), base + 2);
  EXPECT_EQ(t.token_id("<hand_12>"), base + 3 + 12);
  EXPECT_EQ(t.token_id("<obj_3>"), base + 3 + 512 + 3);

  const std::string s = "<hoi> <hand_12> <hand_507> <obj_3> </hoi>";
  const std::vector<int64_t> want = {base, base + 15, base + 3 + 507, base + 518, base + 1, 1};
  EXPECT_EQ(t.encode(s), want);
  EXPECT_EQ(t.decode(t.encode(s)), s);
  // Whitespace next to an added token is dropped: no spaces, or many, give the same ids.
  EXPECT_EQ(t.encode("<hoi><hand_12><hand_507><obj_3></hoi>"), want);
  EXPECT_EQ(t.encode("  <hoi>\t<hand_12>   <hand_507>\n<obj_3> </hoi>  "), want);
  // Longest match first: <hand_12> is not <hand_1> followed by "2>".
  EXPECT_EQ(t.encode("<hand_1><hand_12>", false), (std::vector<int64_t>{base + 4, base + 15}));
}

TEST(LmText, TextMixedWithHoiTokensAndExtraIdsRoundTrips) {
  auto t = trained();
  t.add_tokens(TextTokenizer::hoi_tokens(16, 8));
  const std::string s =
      "The right hand picks up the mug <hoi> <hand_1> <hand_2> <obj_3> </hoi> then <extra_id_0> it slowly.";
  auto ids = t.encode(s);
  EXPECT_EQ(t.decode(ids, false), s);
  EXPECT_EQ(t.decode(ids), "The right hand picks up the mug <hoi> <hand_1> <hand_2> <obj_3> </hoi> then it slowly.");
  // The text after an added token is encoded on its own, as at the start of a text.
  auto then = t.encode("then", false);
  auto at = std::find(ids.begin(), ids.end(), *t.token_id("</hoi>"));
  ASSERT_NE(at, ids.end());
  EXPECT_TRUE(std::equal(then.begin(), then.end(), at + 1));
  EXPECT_EQ(*(at + 1 + then.size()), t.extra_id(0));
  // An added token glued to a word splits it and comes back spaced.
  EXPECT_EQ(t.decode(t.encode("the mug<hoi_mask>it")), "the mug <hoi_mask> it");
  // Literal specials are their ids; decode drops pad and eos always.
  EXPECT_EQ(t.encode("the mug </s> <pad>", false).back(), 0);
  EXPECT_EQ(t.encode("the mug </s>", false).back(), 1);
  EXPECT_EQ(t.encode("<unk>", false), (std::vector<int64_t>{2}));
  EXPECT_EQ(t.decode(t.encode("the mug </s> <pad> <pad>")), "the mug");
  EXPECT_EQ(t.decode({0, 0, 1}), "");
}

TEST(LmText, AddTokensAppendsOnceWithIdsFromSize) {
  auto t = trained();
  const int64_t base = t.size();
  EXPECT_EQ(t.add_tokens({"<a>", "<b>", "<a>"}), 2);
  EXPECT_EQ(t.token_id("<a>"), base);
  EXPECT_EQ(t.token_id("<b>"), base + 1);
  EXPECT_EQ(t.add_tokens({"<a>", "<c>"}), 1) << "a present token is not added again";
  EXPECT_EQ(t.token_id("<c>"), base + 2);
  EXPECT_EQ(t.add_tokens({"<extra_id_3>", "</s>", t.id_to_token(10)}), 0) << "extra ids and pieces are present";
  EXPECT_EQ(t.size(), base + 3);
  EXPECT_EQ(t.added_tokens(), (std::vector<std::string>{"<a>", "<b>", "<c>"}));
  EXPECT_EQ(t.id_to_token(base + 2), "<c>");
  EXPECT_TRUE(contains(message_of([&] { t.add_tokens({""}); }), "non-empty"));
  EXPECT_TRUE(contains(message_of([&] { t.add_tokens({" <d>"}); }), "whitespace"));
  // Copies do not share added tokens.
  auto u = t;
  u.add_tokens({"<e>"});
  EXPECT_EQ(t.size(), base + 3);
  EXPECT_EQ(u.size(), base + 4);
}

TEST(LmText, SaveThenLoadEncodesIdentically) {
  auto t = trained();
  t.add_tokens(TextTokenizer::hoi_tokens(32, 16));
  t.add_tokens({"<caption>"});
  auto dir = temp_dir("saved");
  t.save(dir.string());
  for (const char* f : {"spiece.model", "tokenizer_config.json", "special_tokens_map.json", "added_tokens.json"})
    EXPECT_TRUE(fs::exists(dir / f)) << f;
  EXPECT_EQ(hoi::read_file((dir / "spiece.model").string()), hoi::read_file((model_dir() / "spiece.model").string()));
  auto config = nlohmann::json::parse(hoi::read_file((dir / "tokenizer_config.json").string()));
  EXPECT_EQ(config["tokenizer_class"], "T5Tokenizer");
  EXPECT_EQ(config["extra_ids"], 100);
  EXPECT_EQ(config["eos_token"], "</s>");
  EXPECT_EQ(config["pad_token"], "<pad>");
  EXPECT_EQ(config["unk_token"], "<unk>");
  EXPECT_EQ(config["model_max_length"], 512);
  EXPECT_EQ(config["additional_special_tokens"].size(), 100u);
  EXPECT_EQ(config["additional_special_tokens"][0], "<extra_id_0>");
  auto added = nlohmann::json::parse(hoi::read_file((dir / "added_tokens.json").string()));
  EXPECT_EQ(added.size(), 3u + 32 + 16 + 1) << "only the tokens beyond the extra ids";
  EXPECT_EQ(added["<hoi>"], kVocab + 100);
  EXPECT_EQ(added["<caption>"], kVocab + 100 + 51);

  auto u = TextTokenizer::load(dir.string());
  EXPECT_EQ(u.size(), t.size());
  EXPECT_EQ(u.added_tokens(), t.added_tokens());
  for (const auto& text : kTexts) EXPECT_EQ(u.encode(text), t.encode(text));
  const std::string mixed = "<caption> Both hands lift the box <hoi> <hand_31> <hand_0> <obj_15> </hoi> <extra_id_9>";
  EXPECT_EQ(u.encode(mixed), t.encode(mixed));
  EXPECT_EQ(u.decode(u.encode(mixed), false), mixed);
}

TEST(LmText, LoadsHuggingFaceT5Folders) {
  // flan-t5-base's folder: spiece.model, tokenizer_config.json (newer transformers add
  // added_tokens_decoder and write model_max_length 1e30 for "no limit"), no added_tokens.json.
  auto dir = temp_dir("hf");
  fs::copy_file(model_dir() / "spiece.model", dir / "spiece.model");
  nlohmann::json decoder = {{"0", {{"content", "<pad>"}, {"special", true}}},
                            {"1", {{"content", "</s>"}, {"special", true}}},
                            {"2", {{"content", "<unk>"}, {"special", true}}}};
  for (int i = 0; i < 100; ++i)
    decoder[std::to_string(kVocab + 99 - i)] = {{"content", "<extra_id_" + std::to_string(i) + ">"}, {"special", true}};
  nlohmann::json config = {{"extra_ids", 100},
                           {"model_max_length", 1e30},
                           {"tokenizer_class", "T5Tokenizer"},
                           {"name_or_path", "google/flan-t5-base"},
                           {"added_tokens_decoder", decoder}};
  write(dir / "tokenizer_config.json", config.dump());
  auto t = TextTokenizer::load(dir.string());
  EXPECT_EQ(t.size(), kVocab + 100);
  EXPECT_EQ(t.model_max_length(), std::numeric_limits<int64_t>::max());
  EXPECT_EQ(t.encode(kTexts[0]), trained().encode(kTexts[0]));

  // Extra ids listed in added_tokens.json (as some transformers versions save them) are fine.
  write(dir / "added_tokens.json",
        R"({"<extra_id_0>": )" + std::to_string(kVocab + 99) + R"(, "<hoi>": )" + std::to_string(kVocab + 100) + "}");
  EXPECT_EQ(TextTokenizer::load(dir.string()).token_id("<hoi>"), kVocab + 100);

  // A bare spiece.model: 100 extra ids by default.
  auto bare = temp_dir("bare");
  fs::copy_file(model_dir() / "spiece.model", bare / "spiece.model");
  auto b = TextTokenizer::load(bare.string());
  EXPECT_EQ(b.extra_ids(), 100);
  EXPECT_EQ(b.size(), kVocab + 100);
  write(bare / "tokenizer_config.json", R"({"extra_ids": 4})");
  EXPECT_EQ(TextTokenizer::load(bare.string()).size(), kVocab + 4);
}

TEST(LmText, BadFoldersAndIdsAreErrors) {
  auto t = trained();
  EXPECT_TRUE(contains(message_of([&] { t.decode({5, t.size()}); }), "outside this tokenizer's vocabulary"));
  EXPECT_TRUE(contains(message_of([&] { t.decode({-1}); }), "token id -1"));
  EXPECT_TRUE(contains(message_of([&] { t.id_to_token(t.size()); }), "[0, " + std::to_string(t.size()) + ")"));

  auto none = temp_dir("none");
  EXPECT_TRUE(contains(message_of([&] { TextTokenizer::load((none / "nope").string()); }), "does not exist"));
  EXPECT_TRUE(contains(message_of([&] { TextTokenizer::load(none.string()); }), "has no spiece.model"));

  auto dir = temp_dir("bad");
  write(dir / "spiece.model", "this is not a protobuf");
  auto msg = message_of([&] { TextTokenizer::load(dir.string()); });
  EXPECT_TRUE(contains(msg, (dir / "spiece.model").string())) << msg;
  EXPECT_TRUE(contains(msg, "not a valid SentencePiece model")) << msg;
  auto bytes = hoi::read_file((model_dir() / "spiece.model").string());
  write(dir / "spiece.model", bytes.substr(0, bytes.size() / 2));
  EXPECT_TRUE(contains(message_of([&] { TextTokenizer::load(dir.string()); }), "not a valid SentencePiece model"));

  write(dir / "spiece.model", bytes);
  write(dir / "added_tokens.json", R"({"<hoi>": )");
  msg = message_of([&] { TextTokenizer::load(dir.string()); });
  EXPECT_TRUE(contains(msg, "added_tokens.json: not valid JSON")) << msg;
  write(dir / "added_tokens.json", R"({"<hoi>": "first"})");
  msg = message_of([&] { TextTokenizer::load(dir.string()); });
  EXPECT_TRUE(contains(msg, "added_tokens.json: key \"<hoi>\"")) << msg;
  write(dir / "added_tokens.json", R"({"<hoi>": 5})");
  msg = message_of([&] { TextTokenizer::load(dir.string()); });
  EXPECT_TRUE(contains(msg, "collides with '" + t.id_to_token(5) + "'")) << msg;
  const auto base = std::to_string(kVocab + 100), next = std::to_string(kVocab + 101);
  write(dir / "added_tokens.json", R"({"<hoi>": )" + base + R"(, "</hoi>": )" + base + "}");
  msg = message_of([&] { TextTokenizer::load(dir.string()); });
  EXPECT_TRUE(contains(msg, "both have id " + base)) << msg;
  write(dir / "added_tokens.json", R"({"<hoi>": )" + next + "}");
  msg = message_of([&] { TextTokenizer::load(dir.string()); });
  EXPECT_TRUE(contains(msg, "the next free id is " + base)) << msg;
  write(dir / "added_tokens.json", "{}");
  write(dir / "tokenizer_config.json", R"({"extra_ids": "many"})");
  msg = message_of([&] { TextTokenizer::load(dir.string()); });
  EXPECT_TRUE(contains(msg, "tokenizer_config.json: key \"extra_ids\"")) << msg;
}

// A model trained by spm_train with extra flags; returns its path.
fs::path train_model(const std::string& name, const std::string& flags) {
  auto dir = temp_dir(name);
  write(dir / "in.txt", captions() + "Ｆｕｌｌｗｉｄｔｈ ＡＢＣ and café, naïve ﬁne words.\n<obj> xyz marks\n");
  const std::string cmd = "spm_train --input=" + (dir / "in.txt").string() + " --model_prefix=" + (dir / "m").string() +
                          " --minloglevel=2 --num_threads=1 " + flags + " >/dev/null 2>" + (dir / "err.txt").string();
  EXPECT_EQ(std::system(cmd.c_str()), 0) << cmd << "\n" << hoi::read_file((dir / "err.txt").string());
  return dir / "m.model";
}

// Inputs that exercise normalisation (NFKC, spaces, tabs, malformed UTF-8), unknown characters
// and their runs.
std::vector<std::string> tricky_lines() {
  std::vector<std::string> v = {"  leading and   inner   spaces  ",
                                "\ttabs\tand\vvertical tabs",
                                "Ｆｕｌｌｗｉｄｔｈ ＡＢＣ １２３",
                                "ﬁne ligatures ﬀ ﬃ",
                                "café naïve Ångström",
                                "snowman ☃☃ and 😀 emoji then ☃",
                                "\xff\xfe invalid bytes \xc3",
                                "\xef\xbf\xbd replacement",
                                "…ellipsis—dash ‘quotes’",
                                "x",
                                "Ⅲ ㎏ ㍱ ½",
                                "\x01control\x02 chars",
                                "<obj> xyz marks xyzxyz",
                                "UPPER lower MiXeD 0123456789"};
  auto c = lines(captions());
  v.insert(v.end(), c.begin(), c.begin() + 60);
  v.insert(v.end(), kTexts.begin(), kTexts.end());
  return v;
}

// Our reader gives spm_encode's ids and spm_decode's text for `model`.
void expect_matches_reference_tools(const fs::path& model) {
  const auto m = hoi::lm::SentencePieceModel::from_bytes(hoi::read_file(model.string()), model.string());
  const auto dir = model.parent_path();
  const auto input = tricky_lines();
  std::string all;
  for (const auto& l : input) all += l + "\n";
  write(dir / "lines.txt", all);
  auto got =
      lines(run("spm_encode --model=" + model.string() + " --output_format=id < " + (dir / "lines.txt").string()));
  ASSERT_EQ(got.size(), input.size());
  std::string id_lines;
  for (size_t i = 0; i < input.size(); ++i) {
    std::vector<int64_t> want;
    std::istringstream in(got[i]);
    for (int64_t id; in >> id;) want.push_back(id);
    EXPECT_EQ(m.encode(input[i]), want) << "line " << i << ": '" << input[i] << "'";
    id_lines += got[i] + "\n";
  }
  // Decoding, on the encodings and on id runs with control, unk and bare "▁" pieces.
  std::vector<std::vector<int64_t>> runs;
  for (const auto& l : input) runs.push_back(m.encode(l));
  // (spm_decode answers one line per line: no run may decode to a line break.)
  const auto newline = m.piece_to_id("<0x0A>"), carriage = m.piece_to_id("<0x0D>");
  for (int64_t a = 0; a < std::min<int64_t>(m.size(), 40); ++a) {
    std::vector<int64_t> r = {a, (a * 7 + 3) % m.size(), 0, 2, 2, a};
    r.erase(std::remove_if(r.begin(), r.end(), [&](int64_t id) { return id == newline || id == carriage; }), r.end());
    runs.push_back(r);
  }
  std::string runs_text;
  for (const auto& r : runs) {
    for (size_t k = 0; k < r.size(); ++k) runs_text += (k ? " " : "") + std::to_string(r[k]);
    runs_text += "\n";
  }
  write(dir / "ids.txt", runs_text);
  auto decoded =
      lines(run("spm_decode --model=" + model.string() + " --input_format=id < " + (dir / "ids.txt").string()));
  ASSERT_EQ(decoded.size(), runs.size());
  for (size_t i = 0; i < runs.size(); ++i) EXPECT_EQ(m.decode(runs[i]), decoded[i]) << "ids line " << i;
}

TEST(SentencePiece, MatchesSpmEncodeAndDecode) {
  REQUIRE_SPM_TRAIN();
  if (!have_program("spm_encode") || !have_program("spm_decode")) GTEST_SKIP() << "spm_encode/spm_decode missing";
  expect_matches_reference_tools(model_dir() / "spiece.model");
}

TEST(SentencePiece, MatchesSpmWithByteFallbackUserSymbolsAndIdentityRules) {
  REQUIRE_SPM_TRAIN();
  if (!have_program("spm_encode") || !have_program("spm_decode")) GTEST_SKIP() << "spm_encode/spm_decode missing";
  expect_matches_reference_tools(
      train_model("bytes", "--vocab_size=350 --byte_fallback=true --character_coverage=0.98"));
  expect_matches_reference_tools(train_model("user", "--vocab_size=110 --user_defined_symbols='<obj>,xyz'"));
  expect_matches_reference_tools(train_model(
      "identity",
      "--vocab_size=110 --normalization_rule_name=identity --remove_extra_whitespaces=false --add_dummy_prefix=false"));
  expect_matches_reference_tools(train_model("spaces", "--vocab_size=110 --remove_extra_whitespaces=false"));
}

TEST(SentencePiece, CorruptAndUnsupportedModelsAreErrors) {
  REQUIRE_SPM_TRAIN();
  using hoi::lm::SentencePieceModel;
  auto msg = message_of([] { SentencePieceModel::from_bytes("this is not a protobuf", "x.model"); });
  EXPECT_TRUE(contains(msg, "x.model is not a valid SentencePiece model")) << msg;
  msg = message_of([] { SentencePieceModel::from_bytes("", "empty.model"); });
  EXPECT_TRUE(contains(msg, "empty.model is not a valid SentencePiece model: it has no pieces")) << msg;
  const auto bytes = hoi::read_file((model_dir() / "spiece.model").string());
  msg = message_of([&] { SentencePieceModel::from_bytes(bytes.substr(0, bytes.size() - 100), "cut.model"); });
  EXPECT_TRUE(contains(msg, "cut.model is not a valid SentencePiece model")) << msg;
  EXPECT_TRUE(contains(msg, "running past the end")) << msg;
  msg = message_of([&] { TextTokenizer::from_serialized(bytes.substr(0, 5000), 100, "dir/spiece.model"); });
  EXPECT_TRUE(contains(msg, "dir/spiece.model is not a valid SentencePiece model")) << msg;
  const auto bpe = train_model("bpe", "--vocab_size=80 --model_type=bpe");
  msg = message_of([&] { SentencePieceModel::from_bytes(hoi::read_file(bpe.string()), "bpe.model"); });
  EXPECT_TRUE(contains(msg, "bpe.model is a BPE SentencePiece model; hoigpt reads unigram models")) << msg;
  const auto m = SentencePieceModel::from_bytes(bytes, "spiece.model");
  EXPECT_TRUE(contains(message_of([&] { m.decode({m.size()}); }), "outside [0, " + std::to_string(m.size()) + ")"));
}

TEST(LmText, ModelsWithOtherIdsAreRefused) {
  REQUIRE_SPM_TRAIN();
  // spm_train's defaults (unk 0, bos 1, eos 2) are not T5's.
  const auto path = train_model("default_ids", "--vocab_size=60");
  auto msg = message_of([&] { TextTokenizer::from_serialized(hoi::read_file(path.string()), 100, "default.model"); });
  EXPECT_TRUE(
      contains(msg, "default.model starts with pieces 0 '<unk>' (unknown), 1 '<s>' (control), 2 '</s>' (control)"))
      << msg;
}

TEST(LmText, TheFixtureIsWhatTrainingMakes) {
  REQUIRE_SPM_TRAIN();
  auto dir = temp_dir("fixture");
  write(dir / "captions.txt", captions());
  hoi::lm::train_sentencepiece((dir / "captions.txt").string(), kVocab, (dir / "model").string());
  // spiece.model records the input's path, so the two are compared by what they do: every
  // piece and every caption's ids.
  const auto fresh = TextTokenizer::load((dir / "model").string()), fixture = trained();
  ASSERT_EQ(fresh.size(), fixture.size());
  for (int64_t id = 0; id < fresh.size(); ++id) EXPECT_EQ(fresh.id_to_token(id), fixture.id_to_token(id)) << id;
  for (const auto& line : lines(captions()))
    EXPECT_EQ(fresh.encode(line), fixture.encode(line))
        << line << ": tests/fixtures/lm_text_captions is stale; regenerate it with the command above model_dir()";
  for (const char* f : {"tokenizer_config.json", "special_tokens_map.json", "added_tokens.json"})
    EXPECT_EQ(hoi::read_file((dir / "model" / f).string()), hoi::read_file((model_dir() / f).string())) << f;
}

TEST(LmText, TrainingIsDeterministicAndChecksItsInput) {
  REQUIRE_SPM_TRAIN();
  auto dir = temp_dir("train");
  write(dir / "in.txt", captions());
  hoi::lm::train_sentencepiece((dir / "in.txt").string(), 80, (dir / "a").string(), 10, 3);
  hoi::lm::train_sentencepiece((dir / "in.txt").string(), 80, (dir / "b").string(), 10, 3);
  EXPECT_EQ(hoi::read_file((dir / "a" / "spiece.model").string()),
            hoi::read_file((dir / "b" / "spiece.model").string()));
  EXPECT_EQ(TextTokenizer::load((dir / "a").string()).size(), 90);

  auto msg = message_of([&] { hoi::lm::train_sentencepiece((dir / "none.txt").string(), 80, (dir / "c").string()); });
  EXPECT_TRUE(contains(msg, "none.txt does not exist")) << msg;
  write(dir / "blank.txt", "\n  \n\n");
  msg = message_of([&] { hoi::lm::train_sentencepiece((dir / "blank.txt").string(), 80, (dir / "c").string()); });
  EXPECT_TRUE(contains(msg, "blank.txt has no text")) << msg;
  msg = message_of([&] { hoi::lm::train_sentencepiece((dir / "in.txt").string(), 5000, (dir / "c").string()); });
  EXPECT_TRUE(contains(msg, "Vocabulary size too high (5000)")) << msg;
  EXPECT_TRUE(contains(msg, "--vocab")) << msg;
  EXPECT_FALSE(contains(msg, "trainer_interface.cc")) << "source locations are stripped: " << msg;
  msg = message_of([&] { hoi::lm::train_sentencepiece((dir / "in.txt").string(), 10, (dir / "c").string()); });
  EXPECT_TRUE(contains(msg, "smaller than required_chars")) << msg;
  EXPECT_TRUE(contains(msg, "--vocab")) << msg;
  EXPECT_FALSE(fs::exists(dir / "c")) << "a failed training writes nothing";

  // Without spm_train on PATH the error says how to get it.
  const std::string path = std::getenv("PATH");
  ::setenv("PATH", (dir / "empty_bin").c_str(), 1);
  msg = message_of([&] { hoi::lm::train_sentencepiece((dir / "in.txt").string(), 80, (dir / "c").string()); });
  ::setenv("PATH", path.c_str(), 1);
  EXPECT_TRUE(contains(msg, "spm_train (Debian package `sentencepiece`) is not installed")) << msg;
}

}  // namespace
