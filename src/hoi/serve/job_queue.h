// A bounded queue of jobs run one at a time on a worker thread: what `hoigpt serve` runs its
// generations on. A full queue refuses at once (the server answers 503) rather than stalling.
#pragma once
#include <condition_variable>
#include <cstddef>
#include <deque>
#include <functional>
#include <future>
#include <mutex>
#include <optional>
#include <thread>

namespace hoi::serve {

class JobQueue {
 public:
  // `capacity` jobs may wait or run at once (0 refuses every job).
  explicit JobQueue(size_t capacity);
  ~JobQueue();  // finishes the running job, drops the waiting ones (their futures throw)
  JobQueue(const JobQueue&) = delete;
  JobQueue& operator=(const JobQueue&) = delete;

  // The job's future, or nullopt when the queue is full.
  std::optional<std::future<void>> submit(std::function<void()> job);
  size_t pending() const;  // waiting and running

 private:
  void run();
  size_t capacity_;
  mutable std::mutex mu_;
  std::condition_variable cv_;
  struct Job {
    std::function<void()> fn;
    std::promise<void> done;
  };
  std::deque<Job> jobs_;
  size_t running_ = 0;
  bool stopping_ = false;
  std::thread worker_;
};

}  // namespace hoi::serve
