// Progress lines: throttled redraws on a terminal, periodic lines in logs.
#include "hoi/core/progress.h"

#include <unistd.h>

#include <cstdio>
#include <iomanip>
#include <iostream>
#include <sstream>

namespace hoi {

Progress::Progress(std::string label, int64_t total, std::string unit, std::ostream* out)
    : label_(std::move(label)), unit_(std::move(unit)), total_(total), out_(out ? out : &std::cerr) {
  tty_ = out == nullptr && isatty(fileno(stderr));
  start_ = last_print_ = std::chrono::steady_clock::now();
}

Progress::~Progress() { finish(); }

int64_t Progress::done() const {
  std::lock_guard<std::mutex> lock(mu_);
  return done_;
}

double Progress::elapsed_s() const {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - start_).count();
}

std::string Progress::format_duration(double s) {
  if (!(s >= 0)) return "?";
  const auto t = static_cast<int64_t>(s + 0.5);
  char buf[32];
  if (t < 60)
    std::snprintf(buf, sizeof buf, "%llds", static_cast<long long>(t));
  else if (t < 3600)
    std::snprintf(buf, sizeof buf, "%lldm%02llds", static_cast<long long>(t / 60), static_cast<long long>(t % 60));
  else
    std::snprintf(buf, sizeof buf, "%lldh%02lldm", static_cast<long long>(t / 3600),
                  static_cast<long long>((t / 60) % 60));
  return buf;
}

void Progress::advance(int64_t n, const std::string& status) {
  std::lock_guard<std::mutex> lock(mu_);
  done_ += n;
  if (!status.empty()) status_ = status;
  const auto now = std::chrono::steady_clock::now();
  const double since = std::chrono::duration<double>(now - last_print_).count();
  if ((tty_ && since >= 0.2) || (!tty_ && since >= log_every_s_)) {
    last_print_ = now;
    print_locked(false);
  }
}

void Progress::finish() {
  std::lock_guard<std::mutex> lock(mu_);
  if (finished_) return;
  finished_ = true;
  print_locked(true);
}

void Progress::print_locked(bool final) {
  const double t = elapsed_s();
  const double rate = t > 0 ? done_ / t : 0;
  std::ostringstream line;
  line << label_ << ": " << done_;
  if (total_ > 0) line << "/" << total_ << " (" << (100 * done_ / total_) << "%)";
  if (!unit_.empty()) line << " " << unit_;
  line << std::fixed << std::setprecision(rate < 10 ? 2 : 1) << ", " << rate << "/s";
  if (final)
    line << ", " << format_duration(t);
  else if (total_ > 0 && rate > 0)
    line << ", ETA " << format_duration((total_ - done_) / rate);
  if (!status_.empty()) line << ", " << status_;
  if (tty_)
    *out_ << "\r\033[K" << line.str() << (final ? "\n" : "") << std::flush;
  else
    *out_ << line.str() << "\n" << std::flush;
}

}  // namespace hoi
