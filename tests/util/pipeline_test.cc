#include "src/util/pipeline.h"

#include <gtest/gtest.h>

#include <atomic>
#include <set>
#include <stdexcept>
#include <thread>
#include <vector>

namespace posereg::util {
namespace {

struct Buffer {
  int value = -1;
};

TEST(BlockingQueueTest, FifoAndCloseDrainsWhatIsLeft) {
  BlockingQueue<int> q(3);
  EXPECT_TRUE(q.Push(1));
  EXPECT_TRUE(q.Push(2));
  q.Close();
  EXPECT_FALSE(q.Push(3));
  int v = 0;
  ASSERT_TRUE(q.Pop(&v));
  EXPECT_EQ(v, 1);
  ASSERT_TRUE(q.Pop(&v));
  EXPECT_EQ(v, 2);
  EXPECT_FALSE(q.Pop(&v));
}

TEST(BufferPipelineTest, DeliversEveryItemInOrderReusingTheBuffers) {
  std::vector<Buffer> buffers(3);
  constexpr int kItems = 200;
  std::set<const Buffer*> seen;
  std::vector<int> values;
  {
    BufferPipeline<Buffer> pipeline(Pointers(buffers), [](auto& p) {
      for (int i = 0; i < kItems; ++i) {
        Buffer* b = p.Acquire();
        if (!b) return;
        b->value = i;
        if (!p.Deliver(b)) return;
      }
    });
    while (Buffer* b = pipeline.Next()) {
      seen.insert(b);
      values.push_back(b->value);
      pipeline.Release(b);
    }
    EXPECT_EQ(pipeline.Next(), nullptr);  // stays ended
  }
  ASSERT_EQ(values.size(), static_cast<size_t>(kItems));
  for (int i = 0; i < kItems; ++i) EXPECT_EQ(values[i], i);
  EXPECT_LE(seen.size(), buffers.size());
  for (const Buffer* b : seen) {
    EXPECT_GE(b, buffers.data());
    EXPECT_LT(b, buffers.data() + buffers.size());
  }
}

TEST(BufferPipelineTest, TheProducerFillsTheNextBufferWhileOneIsHeld) {
  // With two buffers, the second arrives while the consumer still holds the
  // first: production overlaps consumption.
  std::vector<Buffer> buffers(2);
  BufferPipeline<Buffer> pipeline(Pointers(buffers), [](auto& p) {
    for (int i = 0; i < 4; ++i) {
      Buffer* b = p.Acquire();
      if (!b) return;
      b->value = i;
      if (!p.Deliver(b)) return;
    }
  });
  Buffer* first = pipeline.Next();
  ASSERT_NE(first, nullptr);
  Buffer* second = pipeline.Next();  // would block forever without overlap
  ASSERT_NE(second, nullptr);
  EXPECT_NE(first, second);
  EXPECT_EQ(first->value, 0);
  EXPECT_EQ(second->value, 1);
  pipeline.Release(first);
  pipeline.Release(second);
  for (int expected = 2; expected < 4; ++expected) {
    Buffer* b = pipeline.Next();
    ASSERT_NE(b, nullptr);
    EXPECT_EQ(b->value, expected);
    pipeline.Release(b);
  }
  EXPECT_EQ(pipeline.Next(), nullptr);
}

TEST(BufferPipelineTest, FinishStopsAnEndlessProducer) {
  std::vector<Buffer> buffers(2);
  std::atomic<bool> returned{false};
  {
    BufferPipeline<Buffer> pipeline(Pointers(buffers), [&](auto& p) {
      for (int i = 0;; ++i) {
        Buffer* b = p.Acquire();
        if (!b) break;
        b->value = i;
        if (!p.Deliver(b)) break;
      }
      EXPECT_TRUE(p.stopped());
      returned = true;
    });
    for (int i = 0; i < 3; ++i) {
      Buffer* b = pipeline.Next();
      ASSERT_NE(b, nullptr);
      EXPECT_EQ(b->value, i);
      pipeline.Release(b);
    }
    pipeline.Finish();
    EXPECT_TRUE(returned.load());
    EXPECT_EQ(pipeline.Next(), nullptr);
  }
}

TEST(BufferPipelineTest, TheDestructorStopsAProducerWaitingForABuffer) {
  // The consumer takes nothing: the producer blocks in Acquire until the
  // pipeline goes out of scope.
  std::vector<Buffer> buffers(1);
  std::atomic<int> produced{0};
  {
    BufferPipeline<Buffer> pipeline(Pointers(buffers), [&](auto& p) {
      while (Buffer* b = p.Acquire()) {
        ++produced;
        if (!p.Deliver(b)) return;
      }
    });
  }
  EXPECT_LE(produced.load(), 1);
}

TEST(BufferPipelineTest, AProducersExceptionReachesTheConsumerAfterItsItems) {
  std::vector<Buffer> buffers(3);
  BufferPipeline<Buffer> pipeline(Pointers(buffers), [](auto& p) {
    for (int i = 0; i < 2; ++i) {
      Buffer* b = p.Acquire();
      b->value = i;
      p.Deliver(b);
    }
    throw std::runtime_error("render failed");
  });
  for (int i = 0; i < 2; ++i) {
    Buffer* b = pipeline.Next();
    ASSERT_NE(b, nullptr);
    EXPECT_EQ(b->value, i);
    pipeline.Release(b);
  }
  try {
    pipeline.Next();
    FAIL() << "no exception";
  } catch (const std::runtime_error& e) {
    EXPECT_STREQ(e.what(), "render failed");
  }
  EXPECT_EQ(pipeline.Next(), nullptr);  // reported once
}

TEST(BufferPipelineTest, FinishDiscardsDeliveredBuffersAndTheProducersError) {
  // The producer delivers both buffers and then fails; the consumer takes
  // none and stops: Next has nothing more to give and nothing to throw.
  std::vector<Buffer> buffers(2);
  std::atomic<int> delivered{0};
  BufferPipeline<Buffer> pipeline(Pointers(buffers), [&](auto& p) {
    for (int i = 0; i < 2; ++i) {
      Buffer* b = p.Acquire();
      b->value = i;
      p.Deliver(b);
      ++delivered;
    }
    throw std::runtime_error("late failure");
  });
  while (delivered.load() < 2) std::this_thread::yield();
  pipeline.Finish();
  EXPECT_EQ(pipeline.Next(), nullptr);
  EXPECT_EQ(pipeline.Next(), nullptr);
}

TEST(BufferPipelineTest, AnEmptyStreamEndsAtOnce) {
  std::vector<Buffer> buffers(2);
  BufferPipeline<Buffer> pipeline(Pointers(buffers), [](auto&) {});
  EXPECT_EQ(pipeline.Next(), nullptr);
}

}  // namespace
}  // namespace posereg::util
