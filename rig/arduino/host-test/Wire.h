// Host-side stand-in for Wire.h that models a PCA9685 at one address: a register file with
// auto-increment, as the sketch writes it (register pointer byte, then data bytes).
#pragma once
#include <stdint.h>
#include <stddef.h>
#include <vector>

#define WIRE_HAS_TIMEOUT 1

class MockWire {
public:
  uint8_t address = 0x40;      // the emulated PCA9685's address
  uint8_t reg[256] = {0};      // its registers
  bool nack = false;           // when true, every transmission fails (endTransmission returns 2)
  uint32_t clock = 0, timeout_us = 0;
  std::vector<std::vector<uint8_t>> log; // every transmission: [address, reg, data...]

  void begin() {}
  void setClock(uint32_t hz) { clock = hz; }
  void setWireTimeout(uint32_t us, bool) { timeout_us = us; }
  void beginTransmission(uint8_t addr) { cur.assign(1, addr); }
  size_t write(uint8_t b) { cur.push_back(b); return 1; }
  size_t write(const uint8_t *b, size_t n) { cur.insert(cur.end(), b, b + n); return n; }
  uint8_t endTransmission() {
    log.push_back(cur);
    if (nack || cur[0] != address) return 2;
    if (cur.size() >= 2) {
      uint8_t r = cur[1];
      bool ai = (reg[0] & 0x20) != 0; // MODE1.AI: auto-increment
      for (size_t i = 2; i < cur.size(); i++) {
        reg[r] = cur[i];
        if (r == 0) reg[0] &= 0x7F; // writing 1 to MODE1.RESTART clears it
        if (ai) r++;
      }
    }
    return 0;
  }

private:
  std::vector<uint8_t> cur;
};
extern MockWire Wire;
