// ctr_common record tap: the serialized messages a real-time publisher sends, also written into a ring in POSIX
// shared memory, so that a recorder on the same host reads them in bulk instead of subscribing.
//
// Why: on the project's 2-core VM each 1 kHz message a writer sends to one more reader costs it a loopback
// sendto and a wake-up of the reader's receive thread (an inter-processor interrupt in a VM): a recorder
// subscribed to measured_js and servo_jv nearly doubled the CPU of the two real-time processes.  The tap costs
// the publisher thread a memcpy of ~300 bytes per message.
//
// Layout (little-endian, fixed sizes): a TapHeader, then n_slots slots of slot_size bytes, each a TapSlotHead and
// the message's CDR bytes (as rcl_publish_serialized_message sends them).  One writer (the publisher thread),
// any number of readers, and no lock: a reader can neither block nor slow the writer, and a killed reader leaves
// nothing held.  Message k (1, 2, 3, ...) goes to slot (k - 1) % n_slots; its slot's seq is 0 while it is written
// and k once it is whole (a seqlock); header.written is the last whole message.  A reader that falls more than
// n_slots behind finds its messages overwritten and counts them lost: never a silent loss.
#pragma once

#include <fcntl.h>
#include <sys/mman.h>
#include <sys/stat.h>
#include <unistd.h>

#include <atomic>
#include <cstdint>
#include <cstring>
#include <stdexcept>
#include <string>
#include <vector>

namespace ctr_rt {

constexpr char kTapMagic[8] = {'C', 'T', 'R', 'T', 'A', 'P', '0', '1'};
constexpr uint32_t kTapVersion = 1;

struct TapHeader {
  char magic[8];
  uint32_t version;
  uint32_t slot_size;   // bytes per slot, TapSlotHead included
  uint32_t n_slots;
  uint32_t writer_pid;
  std::atomic<uint64_t> written;   // the last message written whole (0: none yet)
  char topic[256];                 // the fully qualified topic name
  char type[256];                  // e.g. sensor_msgs/msg/JointState
};

struct TapSlotHead {
  std::atomic<uint64_t> seq;  // the message's number once whole; 0 while it is written
  int64_t stamp_ns;           // CLOCK_REALTIME when it was published [ns] (the bag's receive time)
  uint32_t length;            // CDR bytes that follow
  uint32_t reserved;
};

static_assert(sizeof(std::atomic<uint64_t>) == 8, "the tap needs lock-free 64-bit atomics");

inline size_t tap_bytes(uint32_t n_slots, uint32_t slot_size) {
  return sizeof(TapHeader) + static_cast<size_t>(n_slots) * slot_size;
}

// The writing side, owned by a publisher thread.  The shared-memory object ``name`` ("/ctr_stent_tap...") is
// created (a stale one of the same name replaced) and unlinked when the writer is destroyed.
class TapWriter {
 public:
  TapWriter(const std::string& name, const std::string& topic, const std::string& type, uint32_t n_slots,
            uint32_t slot_size)
      : name_(name) {
    if (n_slots < 2 || slot_size < sizeof(TapSlotHead) + 16 || slot_size % 8 != 0)
      throw std::invalid_argument("tap: n_slots >= 2 and slot_size >= 40, a multiple of 8, needed");
    shm_unlink(name.c_str());
    int fd = shm_open(name.c_str(), O_CREAT | O_EXCL | O_RDWR, 0600);
    if (fd < 0) throw std::runtime_error("tap: shm_open(" + name + ") failed: " + std::strerror(errno));
    bytes_ = tap_bytes(n_slots, slot_size);
    if (ftruncate(fd, static_cast<off_t>(bytes_)) != 0) {
      int e = errno;
      close(fd);
      shm_unlink(name.c_str());
      throw std::runtime_error("tap: ftruncate(" + name + ") failed: " + std::strerror(e));
    }
    void* p = mmap(nullptr, bytes_, PROT_READ | PROT_WRITE, MAP_SHARED, fd, 0);
    close(fd);
    if (p == MAP_FAILED) {
      shm_unlink(name.c_str());
      throw std::runtime_error("tap: mmap(" + name + ") failed: " + std::strerror(errno));
    }
    base_ = static_cast<uint8_t*>(p);
    hdr_ = new (base_) TapHeader();
    hdr_->version = kTapVersion;
    hdr_->slot_size = slot_size;
    hdr_->n_slots = n_slots;
    hdr_->writer_pid = static_cast<uint32_t>(getpid());
    hdr_->written.store(0, std::memory_order_relaxed);
    std::strncpy(hdr_->topic, topic.c_str(), sizeof(hdr_->topic) - 1);
    std::strncpy(hdr_->type, type.c_str(), sizeof(hdr_->type) - 1);
    for (uint32_t i = 0; i < n_slots; ++i) new (slot(i)) TapSlotHead{{0}, 0, 0, 0};
    std::atomic_thread_fence(std::memory_order_release);
    std::memcpy(hdr_->magic, kTapMagic, sizeof(kTapMagic));  // last: a reader sees a whole header or none
  }
  ~TapWriter() {
    if (base_) munmap(base_, bytes_);
    shm_unlink(name_.c_str());
  }
  TapWriter(const TapWriter&) = delete;
  TapWriter& operator=(const TapWriter&) = delete;

  // Append one message (false, and nothing written, when it does not fit a slot).
  bool write(const uint8_t* data, size_t length, int64_t stamp_ns) {
    if (length > hdr_->slot_size - sizeof(TapSlotHead)) {
      too_big_ += 1;
      return false;
    }
    uint64_t k = hdr_->written.load(std::memory_order_relaxed) + 1;
    TapSlotHead* s = slot(static_cast<uint32_t>((k - 1) % hdr_->n_slots));
    s->seq.store(0, std::memory_order_relaxed);
    std::atomic_thread_fence(std::memory_order_release);
    s->stamp_ns = stamp_ns;
    s->length = static_cast<uint32_t>(length);
    std::memcpy(reinterpret_cast<uint8_t*>(s) + sizeof(TapSlotHead), data, length);
    s->seq.store(k, std::memory_order_release);
    hdr_->written.store(k, std::memory_order_release);
    return true;
  }

  uint64_t written() const { return hdr_->written.load(std::memory_order_relaxed); }
  uint64_t too_big() const { return too_big_; }
  const std::string& name() const { return name_; }

 private:
  TapSlotHead* slot(uint32_t i) {
    return reinterpret_cast<TapSlotHead*>(base_ + sizeof(TapHeader) + static_cast<size_t>(i) * hdr_->slot_size);
  }
  std::string name_;
  uint8_t* base_ = nullptr;
  size_t bytes_ = 0;
  TapHeader* hdr_ = nullptr;
  uint64_t too_big_ = 0;
};

struct TapMessage {
  uint64_t seq;
  int64_t stamp_ns;
  std::vector<uint8_t> data;
};

// The reading side (read-only mapping).  read() returns the messages written since the last call, in order, and
// adds to lost() those overwritten before it got to them.  The first read starts at the messages written after
// the reader opened the tap (a late joiner, as a volatile subscription).
class TapReader {
 public:
  explicit TapReader(const std::string& name) : name_(name) {
    int fd = shm_open(name.c_str(), O_RDONLY, 0);
    if (fd < 0) throw std::runtime_error("tap: no shared-memory object " + name + ": " + std::strerror(errno));
    struct stat st {};
    if (fstat(fd, &st) != 0 || static_cast<size_t>(st.st_size) < sizeof(TapHeader)) {
      close(fd);
      throw std::runtime_error("tap: " + name + " is too small for a tap header");
    }
    bytes_ = static_cast<size_t>(st.st_size);
    void* p = mmap(nullptr, bytes_, PROT_READ, MAP_SHARED, fd, 0);
    close(fd);
    if (p == MAP_FAILED) throw std::runtime_error("tap: mmap(" + name + ") failed: " + std::strerror(errno));
    base_ = static_cast<const uint8_t*>(p);
    hdr_ = reinterpret_cast<const TapHeader*>(base_);
    std::atomic_thread_fence(std::memory_order_acquire);
    if (std::memcmp(hdr_->magic, kTapMagic, sizeof(kTapMagic)) != 0 || hdr_->version != kTapVersion ||
        hdr_->n_slots < 2 || hdr_->slot_size < sizeof(TapSlotHead) ||
        tap_bytes(hdr_->n_slots, hdr_->slot_size) > bytes_) {
      munmap(const_cast<uint8_t*>(base_), bytes_);
      throw std::runtime_error("tap: " + name + " is not a version-1 ctr-stent tap (or not whole yet)");
    }
    next_ = hdr_->written.load(std::memory_order_acquire) + 1;
  }
  ~TapReader() {
    if (base_) munmap(const_cast<uint8_t*>(base_), bytes_);
  }
  TapReader(const TapReader&) = delete;
  TapReader& operator=(const TapReader&) = delete;

  // At most ``limit`` messages written since the last read.
  std::vector<TapMessage> read(size_t limit) {
    std::vector<TapMessage> out;
    uint64_t w = hdr_->written.load(std::memory_order_acquire);
    const uint64_t n = hdr_->n_slots;
    if (w >= next_ + n) {  // the writer lapped this reader: the oldest still in the ring is w - n + 1
      lost_ += (w - n + 1) - next_;
      next_ = w - n + 1;
    }
    const size_t payload = hdr_->slot_size - sizeof(TapSlotHead);
    for (; next_ <= w && out.size() < limit; ++next_) {
      const TapSlotHead* s = slot(static_cast<uint32_t>((next_ - 1) % n));
      if (s->seq.load(std::memory_order_acquire) != next_) {
        lost_ += 1;  // overwritten (or being overwritten) since w was read
        continue;
      }
      TapMessage m;
      m.seq = next_;
      m.stamp_ns = s->stamp_ns;
      size_t len = std::min<size_t>(s->length, payload);
      const uint8_t* d = reinterpret_cast<const uint8_t*>(s) + sizeof(TapSlotHead);
      m.data.assign(d, d + len);
      std::atomic_thread_fence(std::memory_order_acquire);
      if (s->seq.load(std::memory_order_relaxed) != next_) {
        lost_ += 1;  // overwritten while it was copied
        continue;
      }
      out.push_back(std::move(m));
    }
    return out;
  }

  uint64_t lost() const { return lost_; }
  uint64_t written() const { return hdr_->written.load(std::memory_order_acquire); }
  uint32_t writer_pid() const { return hdr_->writer_pid; }
  std::string topic() const { return std::string(hdr_->topic, strnlen(hdr_->topic, sizeof(hdr_->topic))); }
  std::string type() const { return std::string(hdr_->type, strnlen(hdr_->type, sizeof(hdr_->type))); }
  uint32_t n_slots() const { return hdr_->n_slots; }

 private:
  const TapSlotHead* slot(uint32_t i) const {
    return reinterpret_cast<const TapSlotHead*>(base_ + sizeof(TapHeader) + static_cast<size_t>(i) * hdr_->slot_size);
  }
  std::string name_;
  const uint8_t* base_ = nullptr;
  size_t bytes_ = 0;
  const TapHeader* hdr_ = nullptr;
  uint64_t next_ = 1;
  uint64_t lost_ = 0;
};

}  // namespace ctr_rt
