// Minimal host-side stand-in for the Arduino core, just what phelp_actuators.ino uses, so that
// the sketch's protocol logic can be compiled with g++ and driven by test_sketch.cpp.
#pragma once
#include <stdint.h>
#include <stddef.h>
#include <string.h>
#include <string>
#include <deque>

#define HIGH 0x1
#define LOW 0x0
#define OUTPUT 0x1

namespace mock {
extern uint32_t now_ms;     // what millis() returns; the test advances it
extern uint8_t pin_mode[70]; // last pinMode per pin (0xFF = never set)
extern uint8_t pin_level[70];
} // namespace mock

inline uint32_t millis() { return mock::now_ms; }
inline void delay(unsigned long ms) { mock::now_ms += (uint32_t)ms; }
inline void pinMode(uint8_t pin, uint8_t mode) { mock::pin_mode[pin] = mode; }
inline void digitalWrite(uint8_t pin, uint8_t level) { mock::pin_level[pin] = level; }

// The serial port: bytes the test queues for the sketch, and everything the sketch wrote.
class MockSerial {
public:
  std::deque<uint8_t> rx;
  std::string tx;
  uint32_t baud = 0;
  void begin(uint32_t b) { baud = b; }
  int available() { return (int)rx.size(); }
  int read() {
    if (rx.empty()) return -1;
    uint8_t c = rx.front();
    rx.pop_front();
    return c;
  }
  size_t write(const uint8_t *buf, size_t n) {
    tx.append((const char *)buf, n);
    return n;
  }
};
extern MockSerial Serial;
