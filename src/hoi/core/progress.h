// Progress of long work on stderr: count, share done, rate, time left and a caller's status
// (e.g. the loss). On a terminal one line is redrawn; in logs (CI, nohup) a line is printed every
// `log_every_s` seconds, so neither floods.
#pragma once
#include <chrono>
#include <cstdint>
#include <iosfwd>
#include <mutex>
#include <string>

namespace hoi {

class Progress {
 public:
  // `unit` names what is counted ("sequences", "steps"). total <= 0: unknown (no ETA).
  Progress(std::string label, int64_t total, std::string unit = "", std::ostream* out = nullptr);
  ~Progress();
  Progress(const Progress&) = delete;
  Progress& operator=(const Progress&) = delete;

  // Thread-safe. Adds `n` to the count; `status` (if not empty) replaces the status text.
  void advance(int64_t n = 1, const std::string& status = "");
  // Prints the final line (once); called by the destructor too.
  void finish();

  int64_t done() const;
  double elapsed_s() const;
  // "1m05s", "42s", "2h03m" — how the line writes durations.
  static std::string format_duration(double seconds);

 private:
  void print_locked(bool final);

  std::string label_, unit_, status_;
  int64_t total_ = 0, done_ = 0;
  std::ostream* out_;
  bool tty_ = false, finished_ = false;
  double log_every_s_ = 10.0;
  std::chrono::steady_clock::time_point start_, last_print_;
  mutable std::mutex mu_;
};

}  // namespace hoi
