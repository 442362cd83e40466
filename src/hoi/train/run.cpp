#include "hoi/train/run.h"

#include <cmath>
#include <filesystem>
#include <limits>
#include <fstream>
#include <ostream>

#include "hoi/core/adamw.h"
#include "hoi/core/error.h"
#include "hoi/core/fault.h"
#include "hoi/core/files.h"
#include "hoi/io/safetensors.h"

namespace fs = std::filesystem;

namespace hoi::train {

void check_loss_terms(const std::string& who, int64_t step, const std::vector<std::pair<std::string, double>>& terms) {
  for (const auto& [name, measured] : terms) {
    const double v = fault_nan(name, step) ? std::numeric_limits<double>::quiet_NaN() : measured;
    if (std::isfinite(v)) continue;
    throw Error(who + ": the loss term '" + name + "' became " + (std::isnan(v) ? "NaN" : v > 0 ? "inf" : "-inf") +
                " at step " + std::to_string(step) +
                "; nothing of this step was saved, so resume from the last checkpoint (--resume) with a lower --lr");
  }
}

uint64_t step_seed(uint64_t seed, int64_t step, uint64_t salt) {
  return seed * 1000003ull + static_cast<uint64_t>(step) * 7919ull + salt;
}

std::vector<nlohmann::json> read_log(const std::string& path, int64_t up_to) {
  std::vector<nlohmann::json> lines;
  if (!fs::exists(path)) return lines;
  std::ifstream in(path);
  for (std::string line; std::getline(in, line);) {
    if (line.empty()) continue;
    auto j = nlohmann::json::parse(line, nullptr, false);
    if (!j.is_object()) continue;
    const bool has_step = j.contains("step");
    if (has_step && !j["step"].is_number_integer()) continue;  // unreadable: skipped
    if (!has_step || j["step"].get<int64_t>() <= up_to) lines.push_back(std::move(j));
  }
  return lines;
}

Run::Run(std::string name, std::string out_dir, bool resume, std::string another,
         std::shared_ptr<dist::Communicator> comm)
    : name_(std::move(name)), out_dir_(std::move(out_dir)), resume_(resume), comm_(comm ? comm : dist::local()) {
  check(!out_dir_.empty(), name_ + ": give the run folder (--out DIR)");
  const bool has_state = fs::exists(state_path());
  if (!resume_ && has_state)
    throw Error(name_ + ": '" + out_dir_ + "' already holds a training run; pass --resume to continue it or " +
                another);
  if (resume_ && !has_state)
    throw Error(name_ + " --resume: '" + out_dir_ + "' holds no train_state.safetensors to resume from");
}

std::string Run::state_path() const { return (fs::path(out_dir_) / "train_state.safetensors").string(); }
std::string Run::log_path() const { return (fs::path(out_dir_) / "log.jsonl").string(); }

Run::Saved Run::resume(AdamW& adam) {
  check(resume_, name_ + ": resume() on a run that was not opened with --resume");
  const auto path = state_path();
  auto st = io::load_safetensors(path);
  adam.load_state(st.tensors, path);
  Saved saved;
  saved.step = adam.steps();
  for (auto& [k, t] : st.tensors)
    if (k.rfind("model.", 0) == 0) saved.weights[k.substr(6)] = t;
  saved.metadata = std::move(st.metadata);
  auto it = saved.metadata.find("step");
  if (it != saved.metadata.end() && it->second != std::to_string(saved.step))
    throw Error(path + ": its metadata says step " + it->second + " but the optimizer state is at step " +
                std::to_string(saved.step) + "; the file is damaged and the run cannot be resumed exactly");
  lines_ = read_log(log_path(), saved.step);
  return saved;
}

std::ostream& Run::log_stream(std::ostream& log) const {
  static std::ostream silent(nullptr);  // a stream without a buffer drops what it is given
  return main() ? log : silent;
}

void Run::synchronize(torch::nn::Module& model, AdamW& adam) const {
  if (comm_->world_size() == 1) return;
  dist::broadcast_module(*comm_, model);
  auto state = adam.state();
  dist::broadcast_tensors(*comm_, state);
  adam.load_state(state, name_ + ": rank 0's optimizer state");
}

void Run::checkpoint(int64_t step, const AdamW& adam, const std::map<std::string, torch::Tensor>& weights,
                     std::map<std::string, std::string> metadata, std::ostream& log) {
  if (!main()) return;
  fs::create_directories(out_dir_);
  auto state = adam.state();
  for (const auto& [k, t] : weights) state["model." + k] = t.detach().cpu().contiguous();
  metadata["step"] = std::to_string(step);
  io::save_safetensors(state_path(), state, metadata);
  std::string text;
  for (const auto& l : lines_) text += l.dump() + "\n";
  hoi::write_file_atomic(log_path(), text);
  if (!hook || lines_.empty()) return;
  try {
    hook(out_dir_, lines_);
  } catch (const Error& e) {
    log << name_ << ": the checkpoint hook failed at step " << step << " (" << e.what() << ")\n";
  }
}

}  // namespace hoi::train
