// The dataset folders `hoigpt serve` shows: each opened once, named by its folder's name, its
// sequences listed with paging and a caption search, and each sequence drawn as an animated
// .glb on request (cached). Names and ids are looked up in the manifests, never joined into
// file paths.
#pragma once
#include <nlohmann/json.hpp>

#include <cstdint>
#include <map>
#include <memory>
#include <mutex>
#include <string>
#include <vector>

#include "hoi/data/dataset.h"
#include "hoi/hand/hand_model.h"
#include "hoi/objects/library.h"

namespace hoi::serve {

// What the page shows of a sequence besides its manifest line, through the chosen hand models
// (loaded once, at first use): the animated .glb, and each hand's contact per frame and deepest
// penetration.
class Drawing {
 public:
  std::vector<uint8_t> glb(const data::HoiSequence& seq, const objects::Object& object) const;
  // {contact_left: [0|1 per frame], contact_right, max_penetration_mm_left, max_penetration_mm_right}
  nlohmann::json contact(const data::HoiSequence& seq, const objects::Object& object) const;

 private:
  void load_hands() const;
  mutable std::once_flag loaded_;
  mutable std::unique_ptr<hand::HandModel> left_, right_;
};

struct Page {
  int64_t offset = 0;  // first item
  int64_t limit = 50;  // items at most (1..500)
  std::string query;   // case-insensitive substring of a caption, the id or the object ("" = all)
  std::string split;   // "" = all
};

class Catalog {
 public:
  // Opens every folder; two folders of the same name get "-2", "-3" appended. Throws hoi::Error
  // naming the folder when one is not a dataset.
  explicit Catalog(const std::vector<std::string>& dirs);

  // [{name, sequences, splits: {train: n, …}, objects}]
  nlohmann::json datasets() const;
  // {total, offset, items: [{id, object, split, frames, fps, captions}]}; throws NotFound.
  nlohmann::json sequences(const std::string& dataset, const Page& page) const;
  // The whole manifest line: captions, actions with their hands and spans, held spans, contact.
  nlohmann::json sequence(const std::string& dataset, const std::string& id) const;
  // The sequence as an animated .glb (hands and object meshes per frame); cached in memory.
  std::shared_ptr<const std::vector<uint8_t>> glb(const std::string& dataset, const std::string& id) const;
  // The sequence itself, for the tasks that take one.
  data::HoiSequence load(const std::string& dataset, const std::string& id) const;

  bool has(const std::string& dataset) const { return sets_.count(dataset) > 0; }
  const Drawing& drawing() const { return drawing_; }

 private:
  struct Set {
    std::unique_ptr<data::Dataset> dataset;
    std::unique_ptr<objects::ObjectLibrary> library;  // built-in objects and the folder's objects/
    std::map<std::string, size_t> index;              // id -> position in sequences()
  };
  const Set& set(const std::string& name) const;
  const data::SequenceInfo& info(const Set& s, const std::string& id, const std::string& name) const;

  Drawing drawing_;
  std::map<std::string, Set> sets_;
  mutable std::mutex mu_;
  mutable std::map<std::string, std::shared_ptr<const std::vector<uint8_t>>> glb_cache_;
  mutable std::vector<std::string> glb_order_;  // oldest first, for a bounded cache
};

// What the API answers 404 with: an unknown dataset, sequence or route.
struct NotFound : std::runtime_error {
  using std::runtime_error::runtime_error;
};

}  // namespace hoi::serve
