// The producer/consumer pipeline: one producer thread fills a fixed set of
// reusable buffers that the calling thread (the consumer) takes in order and
// gives back, so that producing the next buffers overlaps consuming the
// current one and no buffer is allocated after the start (DESIGN.md: touching
// fresh memory is slow here). With n buffers the producer runs up to n - 1
// buffers ahead of the consumer... and at most that: it waits for an empty
// buffer.
//
//   std::vector<Batch> batches(3);
//   BufferPipeline<Batch> pipeline(Pointers(batches), [&](auto& p) {
//     for (int i = 0; i < n; ++i) {
//       Batch* b = p.Acquire();       // nullptr: the consumer stopped
//       if (!b) return;
//       Fill(i, b);
//       if (!p.Deliver(b)) return;
//     }
//   });                               // returning ends the stream
//   while (Batch* b = pipeline.Next()) {  // nullptr: the stream ended
//     Use(*b);
//     pipeline.Release(b);
//   }
//
// Users: the feature cache (src/features/cache_builder.cc: decoding and
// augmentation beside the forward pass) and pretraining
// (src/train/pretrainer.cc: rendering the next batch beside the training
// step).
#ifndef POSEREG_SRC_UTIL_PIPELINE_H_
#define POSEREG_SRC_UTIL_PIPELINE_H_

#include <atomic>
#include <condition_variable>
#include <cstddef>
#include <deque>
#include <exception>
#include <functional>
#include <mutex>
#include <thread>
#include <utility>
#include <vector>

namespace posereg::util {

// A bounded blocking FIFO. Push blocks while full, Pop while empty; Close
// wakes everyone: Push then fails, Pop drains what is left and then fails.
template <typename T>
class BlockingQueue {
 public:
  explicit BlockingQueue(size_t capacity) : capacity_(capacity) {}

  bool Push(T item) {
    std::unique_lock<std::mutex> lock(mutex_);
    not_full_.wait(lock, [&] { return closed_ || items_.size() < capacity_; });
    if (closed_) return false;
    items_.push_back(std::move(item));
    not_empty_.notify_one();
    return true;
  }

  bool Pop(T* item) {
    std::unique_lock<std::mutex> lock(mutex_);
    not_empty_.wait(lock, [&] { return closed_ || !items_.empty(); });
    if (items_.empty()) return false;
    *item = std::move(items_.front());
    items_.pop_front();
    not_full_.notify_one();
    return true;
  }

  void Close() {
    std::lock_guard<std::mutex> lock(mutex_);
    closed_ = true;
    not_full_.notify_all();
    not_empty_.notify_all();
  }

 private:
  const size_t capacity_;
  std::mutex mutex_;
  std::condition_variable not_full_, not_empty_;
  std::deque<T> items_;
  bool closed_ = false;
};

template <typename Buffer>
class BufferPipeline {
 public:
  using Producer = std::function<void(BufferPipeline&)>;

  // Starts `produce` on its own thread, which lives until the producer
  // returns (one persistent thread, so that thread-local state such as a
  // renderer's buffers stays warm). `buffers` (not owned) outlive the
  // pipeline; all start empty.
  BufferPipeline(const std::vector<Buffer*>& buffers, Producer produce)
      : empty_(buffers.size()), full_(buffers.size()) {
    for (Buffer* b : buffers) empty_.Push(b);
    thread_ = std::thread([this, produce = std::move(produce)] {
      try {
        produce(*this);
      } catch (...) {
        failure_ = std::current_exception();
      }
      full_.Close();  // the end of the stream, after the last Deliver
    });
  }

  // Stops and joins (a producer in the middle of a buffer finishes it).
  ~BufferPipeline() { Finish(); }

  BufferPipeline(const BufferPipeline&) = delete;
  BufferPipeline& operator=(const BufferPipeline&) = delete;

  // ---- producer side (the producer's thread).

  // The next empty buffer; blocks while there is none. nullptr once the
  // consumer has stopped the pipeline: the producer should return.
  Buffer* Acquire() {
    Buffer* b = nullptr;
    return empty_.Pop(&b) && !stopped_.load() ? b : nullptr;
  }

  // Hands a filled buffer to the consumer; false once stopped.
  bool Deliver(Buffer* buffer) { return full_.Push(buffer); }

  // True once the consumer has stopped the pipeline, for a producer that
  // checks between steps of a long buffer.
  bool stopped() const { return stopped_.load(); }

  // ---- consumer side (the thread that made the pipeline).

  // The next filled buffer, in the order delivered; blocks while the
  // producer works. nullptr when the producer has returned and every buffer
  // it delivered was taken, or after Finish. If the producer threw, Next
  // rethrows its exception in place of that nullptr (once).
  Buffer* Next() {
    Buffer* b = nullptr;
    // After Finish the delivered buffers left in the queue are discarded.
    if (!stopped_.load() && full_.Pop(&b)) return b;
    Join();
    if (failure_) {
      std::exception_ptr failure = failure_;
      failure_ = nullptr;
      std::rethrow_exception(failure);
    }
    return nullptr;
  }

  // Gives a buffer back to the producer for refilling.
  void Release(Buffer* buffer) { empty_.Push(buffer); }

  // Stops the producer at its next Acquire or Deliver (or stopped() check),
  // waits for its thread to end, and discards buffers not yet taken. A
  // producer's exception is then dropped: the consumer stopped first.
  void Finish() {
    stopped_ = true;
    empty_.Close();
    full_.Close();
    Join();
    failure_ = nullptr;
  }

 private:
  void Join() {
    if (thread_.joinable()) thread_.join();
  }

  BlockingQueue<Buffer*> empty_, full_;
  std::atomic<bool> stopped_{false};
  std::exception_ptr failure_;  // written by the thread before it ends
  std::thread thread_;
};

// The addresses of a vector's elements, for the BufferPipeline constructor.
template <typename T>
std::vector<T*> Pointers(std::vector<T>& items) {
  std::vector<T*> out;
  for (T& item : items) out.push_back(&item);
  return out;
}

}  // namespace posereg::util

#endif  // POSEREG_SRC_UTIL_PIPELINE_H_
