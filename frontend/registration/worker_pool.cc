#include "frontend/registration/worker_pool.h"

#include <algorithm>
#include <atomic>
#include <condition_variable>
#include <cstdint>
#include <mutex>
#include <thread>
#include <vector>

namespace tether::registration {
namespace {

// Spin-waits a little before sleeping: between the loops of one registration lie only tens of
// microseconds of serial work, and a futex wake-up of a sleeping thread costs about as much as
// the loop itself on a virtual machine.
void CpuRelax() {
#if defined(__x86_64__) || defined(__i386__)
  __builtin_ia32_pause();
#else
  std::this_thread::yield();
#endif
}
constexpr int kSpinIterations = 20000;  // ~0.1-0.3 ms

class WorkerPool {
 public:
  static WorkerPool& Instance() {
    static WorkerPool pool;
    return pool;
  }

  ~WorkerPool() {
    {
      std::lock_guard<std::mutex> lock(mutex_);
      stopping_ = true;
      generation_.fetch_add(1);
    }
    wake_.notify_all();
    for (std::thread& t : threads_) t.join();
  }

  // Runs job(w) for w in [0, count), w = 0 here; false (nothing run) when the pool is busy.
  bool TryRun(int count, const std::function<void(int)>& job) {
    std::unique_lock<std::mutex> busy(run_mutex_, std::try_to_lock);
    if (!busy.owns_lock()) return false;
    {
      std::lock_guard<std::mutex> lock(mutex_);
      while (static_cast<int>(threads_.size()) < count - 1) {
        const int index = static_cast<int>(threads_.size()) + 1;
        threads_.emplace_back([this, index] { Loop(index); });
      }
      job_ = &job;
      job_count_ = count;
      pending_.store(count - 1);
      generation_.fetch_add(1, std::memory_order_release);
    }
    wake_.notify_all();
    job(0);
    for (int spin = 0; spin < kSpinIterations && pending_.load(std::memory_order_acquire) != 0; ++spin) CpuRelax();
    if (pending_.load(std::memory_order_acquire) != 0) {
      std::unique_lock<std::mutex> lock(mutex_);
      done_.wait(lock, [this] { return pending_.load() == 0; });
    }
    return true;
  }

 private:
  void Loop(int index) {
    uint64_t seen = 0;
    for (;;) {
      for (int spin = 0; spin < kSpinIterations && generation_.load(std::memory_order_acquire) == seen; ++spin) {
        CpuRelax();
      }
      const std::function<void(int)>* job;
      int count;
      {
        std::unique_lock<std::mutex> lock(mutex_);
        wake_.wait(lock, [&] { return generation_.load() != seen; });
        if (stopping_) return;
        seen = generation_.load();
        job = job_;
        count = job_count_;
      }
      if (index >= count) continue;  // this loop needs fewer workers
      (*job)(index);
      if (pending_.fetch_sub(1, std::memory_order_acq_rel) == 1) {
        std::lock_guard<std::mutex> lock(mutex_);
        done_.notify_one();
      }
    }
  }

  std::mutex run_mutex_;  // one loop at a time
  std::mutex mutex_;      // guards job_, job_count_, stopping_ and the sleeps
  std::condition_variable wake_, done_;
  std::vector<std::thread> threads_;
  const std::function<void(int)>* job_ = nullptr;
  int job_count_ = 0;
  std::atomic<int> pending_{0};
  std::atomic<uint64_t> generation_{0};
  bool stopping_ = false;
};

}  // namespace

void ParallelFor(size_t n, int threads, const std::function<void(size_t, size_t, int)>& body) {
  const int workers = std::max(1, std::min<int>(threads, static_cast<int>(n / 256) + 1));
  const size_t chunk = (n + workers - 1) / workers;
  const auto run_chunk = [&](int w) {
    body(std::min(n, w * chunk), std::min(n, (w + 1) * chunk), w);
  };
  if (workers > 1 && WorkerPool::Instance().TryRun(workers, run_chunk)) return;
  for (int w = 0; w < workers; ++w) run_chunk(w);
}

}  // namespace tether::registration
