#include "hoi/serve/catalog.h"

#include <algorithm>
#include <cctype>
#include <filesystem>

#include "hoi/core/error.h"
#include "hoi/hand/hand_model.h"
#include "hoi/measure/contact.h"
#include "hoi/objects/library.h"
#include "hoi/render/glb_writer.h"
#include "hoi/viz/sequence_view.h"

namespace hoi::serve {

namespace fs = std::filesystem;

namespace {
constexpr size_t kGlbCacheEntries = 64;

std::string lower(std::string s) {
  for (auto& c : s) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  return s;
}

bool matches(const data::SequenceInfo& info, const std::string& q) {
  if (q.empty()) return true;
  if (lower(info.id).find(q) != std::string::npos || lower(info.object).find(q) != std::string::npos) return true;
  for (const auto& c : info.captions)
    if (lower(c).find(q) != std::string::npos) return true;
  return false;
}
}  // namespace

void Drawing::load_hands() const {
  std::call_once(loaded_, [this] {  // a load that throws is tried again next time
    auto left = hand::load_chosen_hand(hand::Side::kLeft);
    right_ = hand::load_chosen_hand(hand::Side::kRight);
    left_ = std::move(left);
  });
}

std::vector<uint8_t> Drawing::glb(const data::HoiSequence& seq, const objects::Object& object) const {
  load_hands();
  return render::encode_glb(viz::sequence_meshes(seq, *left_, *right_, object));
}

nlohmann::json Drawing::contact(const data::HoiSequence& seq, const objects::Object& object) const {
  load_hands();
  const auto m = measure::measure_frames(measure::pose_sequence(seq, *left_, *right_), object);
  nlohmann::json j;
  for (int k = 0; k < 2; ++k) {
    const std::string side = k == 0 ? "left" : "right";
    auto c = m.contact[k].to(torch::kInt).contiguous();
    j["contact_" + side] = std::vector<int>(c.data_ptr<int>(), c.data_ptr<int>() + c.numel());
    j["max_penetration_mm_" + side] = m.penetration_m[k].max().item<double>() * 1000.0;
  }
  return j;
}

Catalog::Catalog(const std::vector<std::string>& dirs) {
  for (const auto& dir : dirs) {
    std::string base = fs::path(dir).filename().string();
    if (base.empty()) base = fs::path(dir).parent_path().filename().string();
    if (base.empty()) base = "data";
    std::string name = base;
    for (int k = 2; sets_.count(name); ++k) name = base + "-" + std::to_string(k);
    Set s;
    s.dataset = std::make_unique<data::Dataset>(data::Dataset::open(dir, objects::dataset_object_names(dir)));
    s.library = std::make_unique<objects::ObjectLibrary>(objects::dataset_library_options(dir));
    const auto& seqs = s.dataset->sequences();
    for (size_t i = 0; i < seqs.size(); ++i) s.index[seqs[i].id] = i;
    sets_.emplace(name, std::move(s));
  }
}

const Catalog::Set& Catalog::set(const std::string& name) const {
  auto it = sets_.find(name);
  if (it == sets_.end()) throw NotFound("no dataset '" + name + "'; GET /api/datasets lists the served ones");
  return it->second;
}

const data::SequenceInfo& Catalog::info(const Set& s, const std::string& id, const std::string& name) const {
  auto it = s.index.find(id);
  if (it == s.index.end())
    throw NotFound("dataset '" + name + "' has no sequence '" + id + "'; list them with GET /api/datasets/" + name +
                   "/sequences");
  return s.dataset->sequences()[it->second];
}

nlohmann::json Catalog::datasets() const {
  auto out = nlohmann::json::array();
  for (const auto& [name, s] : sets_) {
    nlohmann::json splits = nlohmann::json::object();
    std::map<std::string, int64_t> objects;
    for (const auto& i : s.dataset->sequences()) {
      splits[i.split] = splits.value(i.split, 0) + 1;
      ++objects[i.object];
    }
    out.push_back({{"name", name},
                   {"sequences", s.dataset->sequences().size()},
                   {"splits", splits},
                   {"objects", objects}});
  }
  return out;
}

nlohmann::json Catalog::sequences(const std::string& dataset, const Page& page) const {
  check(page.offset >= 0, "offset must be 0 or more");
  check(page.limit >= 1 && page.limit <= 500, "limit must be from 1 to 500");
  const auto& s = set(dataset);
  const std::string q = lower(page.query);
  auto items = nlohmann::json::array();
  int64_t total = 0;
  for (const auto& i : s.dataset->sequences()) {
    if ((!page.split.empty() && i.split != page.split) || !matches(i, q)) continue;
    if (total >= page.offset && total < page.offset + page.limit)
      items.push_back({{"id", i.id},
                       {"object", i.object},
                       {"split", i.split},
                       {"frames", i.n_frames},
                       {"fps", i.fps},
                       {"captions", i.captions}});
    ++total;
  }
  return {{"total", total}, {"offset", page.offset}, {"items", items}};
}

nlohmann::json Catalog::sequence(const std::string& dataset, const std::string& id) const {
  const auto& s = set(dataset);
  auto j = data::to_json(info(s, id, dataset));
  // Per-frame contact and depth for the timeline, measured as `data stats` measures them.
  const auto seq = s.dataset->load(id);
  if (s.library->contains(seq.object)) j.update(drawing_.contact(seq, *s.library->get(seq.object)));
  j["frames"] = seq.n_frames();
  return j;
}

data::HoiSequence Catalog::load(const std::string& dataset, const std::string& id) const {
  const auto& s = set(dataset);
  info(s, id, dataset);  // an unknown id is NotFound, not a file error
  return s.dataset->load(id);
}

std::shared_ptr<const std::vector<uint8_t>> Catalog::glb(const std::string& dataset, const std::string& id) const {
  const std::string key = dataset + "\n" + id;
  {
    std::lock_guard<std::mutex> lock(mu_);
    if (auto it = glb_cache_.find(key); it != glb_cache_.end()) return it->second;
  }
  const auto seq = load(dataset, id);
  const auto& lib = *set(dataset).library;
  check(lib.contains(seq.object), "sequence '" + id + "' is of object '" + seq.object +
                                      "', which the object library lacks; it cannot be drawn");
  auto bytes = std::make_shared<const std::vector<uint8_t>>(drawing_.glb(seq, *lib.get(seq.object)));
  std::lock_guard<std::mutex> lock(mu_);
  if (!glb_cache_.count(key)) {
    glb_cache_[key] = bytes;
    glb_order_.push_back(key);
    if (glb_order_.size() > kGlbCacheEntries) {
      glb_cache_.erase(glb_order_.front());
      glb_order_.erase(glb_order_.begin());
    }
  }
  return bytes;
}

}  // namespace hoi::serve
