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
  Job j{std::move(job), {}};
  auto f = j.done.get_future();
  jobs_.push_back(std::move(j));
  cv_.notify_one();
  return f;
}

size_t JobQueue::pending() const {
  std::lock_guard<std::mutex> lock(mu_);
  return jobs_.size() + running_;
}

void JobQueue::run() {
  for (;;) {
    Job job;
    {
      std::unique_lock<std::mutex> lock(mu_);
      cv_.wait(lock, [this] { return stopping_ || !jobs_.empty(); });
      if (stopping_) return;
      job = std::move(jobs_.front());
      jobs_.pop_front();
      ++running_;
    }
    std::exception_ptr error;
    try {
      job.fn();
    } catch (...) {
      error = std::current_exception();
    }
    // The slot is free before the waiter hears of the result, so a client that sends its next
    // request the moment it has the answer is never refused by the job it just received.
    {
      std::lock_guard<std::mutex> lock(mu_);
      --running_;
    }
    if (error)
      job.done.set_exception(error);
    else
      job.done.set_value();
  }
}

}  // namespace hoi::serve
