#include "hoi/serve/job_queue.h"

namespace hoi::serve {

JobQueue::JobQueue(size_t capacity) : capacity_(capacity), worker_([this] { run(); }) {}

JobQueue::~JobQueue() {
  {
    std::lock_guard<std::mutex> lock(mu_);
    stopping_ = true;
    jobs_.clear();
  }
  cv_.notify_all();
  worker_.join();
}

std::optional<std::future<void>> JobQueue::submit(std::function<void()> job) {
  std::lock_guard<std::mutex> lock(mu_);
  if (stopping_ || jobs_.size() + running_ >= capacity_) return std::nullopt;
  std::packaged_task<void()> task(std::move(job));
  auto f = task.get_future();
  jobs_.push_back(std::move(task));
  cv_.notify_one();
  return f;
}

size_t JobQueue::pending() const {
  std::lock_guard<std::mutex> lock(mu_);
  return jobs_.size() + running_;
}

void JobQueue::run() {
  for (;;) {
    std::packaged_task<void()> task;
    {
      std::unique_lock<std::mutex> lock(mu_);
      cv_.wait(lock, [this] { return stopping_ || !jobs_.empty(); });
      if (stopping_) return;
      task = std::move(jobs_.front());
      jobs_.pop_front();
      ++running_;
    }
    task();  // an exception goes into the future
    std::lock_guard<std::mutex> lock(mu_);
    --running_;
  }
}

}  // namespace hoi::serve
