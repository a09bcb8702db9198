// Host test of phelp_actuators.ino: compiles the sketch unchanged against the mocks in this
// folder, feeds it protocol lines and checks every reply and the PCA9685 registers it writes.
// Build and run: make -C rig/arduino/host-test   (or see the README).
#include "Arduino.h"
#include "Wire.h"

#include "../phelp_actuators/phelp_actuators.ino"

#include <cstdio>
#include <vector>

namespace mock {
uint32_t now_ms = 0;
uint8_t pin_mode[70];
uint8_t pin_level[70];
} // namespace mock
MockSerial Serial;
MockWire Wire;

static int failures = 0;
static int checks = 0;

#define CHECK(cond, what)                                                                    \
  do {                                                                                       \
    checks++;                                                                                \
    if (!(cond)) {                                                                           \
      failures++;                                                                            \
      std::printf("FAIL line %d: %s\n", __LINE__, what);                                     \
    }                                                                                        \
  } while (0)

// Sends `text` to the sketch, runs loop() until it has read everything, returns what it wrote.
static std::string feed(const std::string &text) {
  for (char c : text) Serial.rx.push_back((uint8_t)c);
  for (int i = 0; i < 4 && !Serial.rx.empty(); i++) loop();
  loop();
  std::string got = Serial.tx;
  Serial.tx.clear();
  return got;
}

static void expect(const std::string &in, const std::string &want, const char *what) {
  std::string got = feed(in);
  if (got != want) {
    std::printf("  sent    %s\n  wanted  %s\n  got     %s\n", in.c_str(), want.c_str(), got.c_str());
  }
  CHECK(got == want, what);
}

static std::string pwmLine(uint32_t seq, const std::vector<int> &u) {
  std::string s = "PWM " + std::to_string(seq);
  for (int v : u) s += " " + std::to_string(v);
  return s;
}
static std::string appliedLine(const std::vector<int> &u) {
  std::string s = "APPLIED " + std::to_string(mock::now_ms);
  for (int v : u) s += " " + std::to_string(v);
  return s + "\n";
}

// LEDn registers of PCA9685 output n: ON_L, ON_H, OFF_L, OFF_H.
static std::vector<int> led(int n) {
  const uint8_t *r = &Wire.reg[0x06 + 4 * n];
  return {r[0], r[1], r[2], r[3]};
}

int main() {
  memset(mock::pin_mode, 0xFF, sizeof(mock::pin_mode));
  mock::now_ms = 1000;
  setup();

  // Start-up: HELLO, serial settings, PCA9685 at ~1 kHz, awake, every output full off, OE low.
  CHECK(Serial.tx == "HELLO phelp-actuators-1.0 16\n", "HELLO <firmware> <n_channels> on start");
  Serial.tx.clear();
  CHECK(Serial.baud == 115200, "115200 baud");
  CHECK(Wire.reg[0xFE] == 5, "PRE_SCALE 5: 25 MHz / (4096 * 6) = 1017 Hz");
  CHECK(Wire.reg[0x00] == 0x20, "MODE1: awake, auto-increment (RESTART written as 1 clears)");
  CHECK(Wire.reg[0x01] == 0x04, "MODE2: totem-pole outputs");
  bool allOff = true;
  for (int n = 0; n < 16; n++) allOff = allOff && led(n) == std::vector<int>({0, 0, 0, 0x10});
  CHECK(allOff, "every output full off after setup");
  bool dirOut = true;
  for (int p = 0; p < 16; p++) dirOut = dirOut && mock::pin_mode[22 + p] == OUTPUT;
  CHECK(dirOut, "direction pins 22..37 are outputs");
  CHECK(mock::pin_mode[7] == OUTPUT && mock::pin_level[7] == LOW, "/OE enabled (low) after init");

  // No command yet: the watchdog is not armed, so silence sends nothing.
  mock::now_ms += 5000;
  expect("", "", "no WATCHDOG before the first command");

  expect("PING 7\n", "PONG 7 " + std::to_string(mock::now_ms) + "\n", "PING -> PONG <seq> <rig_ms>");
  expect("PING 4294967295\r\n", "PONG 4294967295 " + std::to_string(mock::now_ms) + "\n",
         "largest u32 seq; '\\r' before '\\n' ignored");

  std::vector<int> u(16, 0);
  u[0] = 4000;
  u[1] = -4000;
  u[2] = 2000;
  u[3] = -1;
  u[15] = 3999;
  expect(pwmLine(1, u) + "\n", "OK 1\n" + appliedLine(u), "PWM that changes: OK, then APPLIED");
  CHECK(led(0) == std::vector<int>({0, 0x10, 0, 0}), "u = 4000 -> full on");
  CHECK(mock::pin_level[22] == HIGH, "u > 0 -> direction pin at the heating level");
  CHECK(led(1) == std::vector<int>({0, 0x10, 0, 0}), "u = -4000 -> full on");
  CHECK(mock::pin_level[23] == LOW, "u < 0 -> direction pin at the cooling level");
  CHECK(led(2) == std::vector<int>({0, 0, 0, 8}), "u = 2000 -> 2048 counts (0x800)");
  CHECK(led(3) == std::vector<int>({0, 0, 1, 0}), "u = -1 -> 1 count");
  CHECK(led(15) == std::vector<int>({0, 0, 0xFE, 0x0F}), "u = 3999 -> 4094 counts");
  CHECK(led(4) == std::vector<int>({0, 0, 0, 0x10}), "u = 0 -> full off");

  expect(pwmLine(2, u) + "\n", "OK 2\n", "PWM that changes nothing: OK only");

  // Refused and malformed lines change nothing.
  std::vector<int> bad = u;
  bad[5] = 4001;
  expect(pwmLine(3, bad) + "\n", "ERR 3 out_of_range\n", "value 4001 -> ERR <seq> out_of_range");
  bad[5] = -99999999;
  expect(pwmLine(4, bad) + "\n", "ERR 4 out_of_range\n", "huge integer is out of range, not malformed");
  std::string malformed[] = {
      "\n", "   \n", "PING\n", "PING x\n", "PWM 1\n", "STOP\n", "PING +1\n",
      "PING -1\n", "PING 4294967296\n", "PING 1 2\n", "STOP 1 0\n", "PWM 5 1 2 3\n",
      pwmLine(6, std::vector<int>(15, 0)) + "\n", pwmLine(7, std::vector<int>(17, 0)) + "\n",
      "PWM 8 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 1.5\n", "PWM 9 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 -\n",
      "PWM 9 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 4001x\n", "PWM 9 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 +1\n", "PWM 10 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0\r\r\n"};
  for (const std::string &m : malformed) expect(m, "ERR 0 malformed\n", ("malformed: " + m).c_str());
  std::string unknown[] = {"FOO 1\n", "pwm 1 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0\n", "FOO x\n", "OK 1\n"};
  for (const std::string &m : unknown) expect(m, "ERR 0 unknown_verb\n", ("unknown verb: " + m).c_str());
  CHECK(led(0) == std::vector<int>({0, 0x10, 0, 0}), "refused / malformed lines left outputs alone");

  expect(std::string("PING 1\0\n", 8), "ERR 0 malformed\n", "a NUL inside the seq: malformed");
  expect(std::string("PI\0NG 1\n", 8), "ERR 0 unknown_verb\n", "a NUL inside the verb: unknown verb");
  expect("PING 1\xff\n", "ERR 0 not_utf8\n", "invalid UTF-8 -> not_utf8");
  expect("PING 1\xc3\n", "ERR 0 not_utf8\n", "truncated UTF-8 sequence -> not_utf8");
  expect("PING 1\xed\xa0\x80\n", "ERR 0 not_utf8\n", "UTF-8 surrogate -> not_utf8");
  expect("P\xc3\xa9NG 1\n", "ERR 0 unknown_verb\n", "valid UTF-8, unknown verb");
  expect("PING 1\xc3\xa9\n", "ERR 0 malformed\n", "valid UTF-8 in the seq: malformed");
  expect("  PING\t11  \n", "PONG 11 " + std::to_string(mock::now_ms) + "\n", "runs of blanks separate");
  expect("PING 12\nPING 13\n",
         "PONG 12 " + std::to_string(mock::now_ms) + "\nPONG 13 " + std::to_string(mock::now_ms) + "\n",
         "two lines in one read");

  // Line length: 256 bytes including '\n' is accepted, 257 is rejected, and the next line works.
  std::string longLine = "PING " + std::string(249, '0') + "5"; // 256 bytes with its '\n'
  CHECK(longLine.size() == 255, "test line is 255 bytes + newline");
  expect(longLine + "\n", "PONG 5 " + std::to_string(mock::now_ms) + "\n", "256-byte line accepted");
  expect("PING 0" + longLine.substr(5) + "\n", "ERR 0 too_long\n", "257-byte line rejected once");
  expect("PING 0" + longLine.substr(5), "ERR 0 too_long\n", "rejected at its 256th byte, before any newline");
  expect("more bytes of the same line\n", "", "rest of the overlong line dropped silently");
  expect(std::string(1000, 'A') + "\nPING 14\n", "ERR 0 too_long\nPONG 14 " + std::to_string(mock::now_ms) + "\n",
         "overlong line resynchronized at the next newline");
  std::string longCr = longLine + "\r"; // '\r' counts toward the 256 bytes
  expect(longCr + "\n", "ERR 0 too_long\n", "255 bytes + '\\r' + '\\n' is 257: rejected");

  // Direction flip: output switched off before the direction pin changes.
  Wire.log.clear();
  std::vector<int> flip = u;
  flip[0] = -4000;
  expect(pwmLine(20, flip) + "\n", "OK 20\n" + appliedLine(flip), "sign change applied");
  CHECK(Wire.log.size() == 2 && Wire.log[0] == std::vector<uint8_t>({0x40, 0x06, 0, 0, 0, 0x10}) &&
            Wire.log[1] == std::vector<uint8_t>({0x40, 0x06, 0, 0x10, 0, 0}),
        "sign change: full off, then full on; only the changed channel is written");
  CHECK(mock::pin_level[22] == LOW, "direction pin flipped");

  // Watchdog: 2000 ms after the last accepted command, once, outputs to 0, then re-armed.
  mock::now_ms += 1999;
  expect("", "", "no WATCHDOG at 1999 ms");
  mock::now_ms += 1;
  expect("", "WATCHDOG " + std::to_string(mock::now_ms) + "\n" + appliedLine(std::vector<int>(16, 0)),
         "WATCHDOG at 2000 ms, then APPLIED zeros");
  CHECK(led(0) == std::vector<int>({0, 0, 0, 0x10}) && led(2) == std::vector<int>({0, 0, 0, 0x10}),
        "watchdog switched the outputs off");
  mock::now_ms += 10000;
  expect("", "", "WATCHDOG only once per silence");
  expect(pwmLine(21, bad) + "\n", "ERR 21 out_of_range\n", "refused PWM");
  mock::now_ms += 5000;
  expect("", "", "a refused PWM does not re-arm the watchdog");
  expect("STOP 22\n", "OK 22\n", "STOP when already 0: OK only");
  mock::now_ms += 2000;
  expect("", "WATCHDOG " + std::to_string(mock::now_ms) + "\n", "STOP re-arms; outputs 0: no APPLIED");
  expect("PING\n", "ERR 0 malformed\n", "a malformed line");
  mock::now_ms += 3000;
  expect("", "", "a malformed line does not re-arm the watchdog");

  // A line arriving after the deadline, before the watchdog ran: WATCHDOG first (as the emulator).
  expect(pwmLine(25, u) + "\n", "OK 25\n" + appliedLine(u), "PWM");
  mock::now_ms += 2500;
  for (char c : std::string("PING 26\n")) Serial.rx.push_back((uint8_t)c);
  for (int i = 0; i < 8; i++) feedByte((char)Serial.read()); // bytes only, no loop() tick
  {
    std::string want = "WATCHDOG " + std::to_string(mock::now_ms) + "\n" +
                       appliedLine(std::vector<int>(16, 0)) + "PONG 26 " + std::to_string(mock::now_ms) + "\n";
    CHECK(Serial.tx == want, "late line: WATCHDOG, APPLIED zeros, then the reply");
    Serial.tx.clear();
  }

  // STOP from non-zero outputs.
  expect(pwmLine(30, u) + "\n", "OK 30\n" + appliedLine(u), "PWM");
  expect("STOP 31\n", "OK 31\n" + appliedLine(std::vector<int>(16, 0)), "STOP: OK, then APPLIED zeros");

  // rig_ms wraps: the watchdog keeps working across the wrap of millis().
  mock::now_ms = 0xFFFFFF00u;
  expect("", "WATCHDOG " + std::to_string(mock::now_ms) + "\n", "silence since STOP 31: WATCHDOG, no APPLIED");
  expect(pwmLine(40, u) + "\n", "OK 40\n" + appliedLine(u), "PWM just before the clock wraps");
  mock::now_ms = 0xFFFFFF00u + 1999u; // wrapped
  expect("", "", "no WATCHDOG at 1999 ms across the wrap");
  mock::now_ms += 1;
  expect("", "WATCHDOG " + std::to_string(mock::now_ms) + "\n" + appliedLine(std::vector<int>(16, 0)),
         "WATCHDOG at 2000 ms across the wrap");

  // I2C failure: ERR <seq> i2c_error, outputs forced off, APPLIED reports what the rig believes.
  expect(pwmLine(50, u) + "\n", "OK 50\n" + appliedLine(u), "PWM");
  Wire.nack = true;
  std::vector<int> v = u;
  v[7] = 100;
  expect(pwmLine(51, v) + "\n", "ERR 51 i2c_error\n" + appliedLine(std::vector<int>(16, 0)),
         "I2C NACK -> ERR <seq> i2c_error, then APPLIED zeros");
  CHECK(mock::pin_level[7] == HIGH, "I2C failure: /OE high (outputs disabled)");
  Wire.nack = false;
  Wire.log.clear();
  std::vector<int> w(16, 0);
  w[9] = 50;
  expect(pwmLine(52, w) + "\n", "OK 52\n" + appliedLine(w), "bus back: PWM accepted");
  CHECK(Wire.log.size() == 16, "after a failure every channel is rewritten, not only changed ones");
  CHECK(led(0) == std::vector<int>({0, 0, 0, 0x10}) && led(9) == std::vector<int>({0, 0, 51, 0}),
        "registers hold the new commands (50 -> 51 counts)");
  CHECK(mock::pin_level[7] == LOW, "/OE low again");
  Wire.log.clear();
  w[9] = 60;
  expect(pwmLine(53, w) + "\n", "OK 53\n" + appliedLine(w), "PWM");
  CHECK(Wire.log.size() == 1, "then only changed channels again");

  std::printf("%d checks, %d failures\n", checks, failures);
  return failures == 0 ? 0 : 1;
}
