#include "hoi/core/fault.h"

#include <csignal>
#include <cstdlib>
#include <map>
#include <mutex>
#include <sstream>
#include <vector>

#include "hoi/core/error.h"
#include "hoi/core/whole_number.h"

namespace hoi {
namespace {

struct Spec {
  std::string what, where;  // "kill" / "nan", the point or the term
  int64_t n = 0;            // the pass (kill) or the step (nan)
};

const std::vector<Spec>& specs() {
  static const std::vector<Spec> list = [] {
    std::vector<Spec> out;
    const char* env = std::getenv("HOIGPT_FAULT");
    if (env == nullptr || *env == '\0') return out;
    std::stringstream ss(env);
    for (std::string item; std::getline(ss, item, ',');) {
      const auto at = item.find('@'), hash = item.find('#');
      const auto bad = [&] {
        return Error("HOIGPT_FAULT: '" + item +
                     "' is not kill@write#N or nan@TERM#STEP; unset HOIGPT_FAULT to run normally");
      };
      if (at == std::string::npos || hash == std::string::npos || hash < at) throw bad();
      Spec s{item.substr(0, at), item.substr(at + 1, hash - at - 1), 0};
      const auto n = whole_number(item.substr(hash + 1));
      if (!n || *n < 1 || (s.what != "kill" && s.what != "nan") || s.where.empty() ||
          (s.what == "kill" && s.where != "write"))
        throw bad();
      s.n = *n;
      out.push_back(s);
    }
    return out;
  }();
  return list;
}

}  // namespace

void fault_point(const std::string& point) {
  if (specs().empty()) return;
  static std::mutex mutex;
  static std::map<std::string, int64_t> passes;
  std::lock_guard<std::mutex> lock(mutex);
  const int64_t pass = ++passes[point];
  for (const auto& s : specs())
    if (s.what == "kill" && s.where == point && s.n == pass) std::raise(SIGKILL);
}

bool fault_nan(const std::string& term, int64_t step) {
  for (const auto& s : specs())
    if (s.what == "nan" && s.where == term && s.n == step) return true;
  return false;
}

}  // namespace hoi
