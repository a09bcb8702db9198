// phelp_actuators.ino: actuator firmware for the PHELP plate rig (Arduino Mega 2560).
//
// Speaks the actuator link of rig protocol version 1 (shared/spec/rig-protocol.md) on the USB
// serial port, 115200 baud 8N1, and drives 16 Peltier H-bridges: the magnitude of each command
// goes to one output of a PCA9685 12-bit PWM board (I2C), its sign to one direction pin.
//
//   host -> rig:  PWM <seq> <u0> ... <u15>   (-4000..4000)  -> OK <seq>, then APPLIED if changed
//                 STOP <seq>                                 -> OK <seq>, then APPLIED if changed
//                 PING <seq>                                 -> PONG <seq> <rig_ms>
//   rig -> host:  HELLO <firmware> 16, APPLIED <rig_ms> <u0..u15>, WATCHDOG <rig_ms>,
//                 ERR 0 malformed | unknown_verb | too_long (unreadable line, nothing changes),
//                 ERR <seq> out_of_range (a value outside -4000..4000, nothing changes),
//                 ERR <seq> i2c_error (PCA9685 did not acknowledge: outputs forced off, see apply()).
//                 ERR 0 not_utf8 (a line that is not valid UTF-8).
// Parsing, reasons and the watchdog mirror the twin's emulator (crates/rig-link: actuator_wire.rs,
// firmware.rs): the watchdog is armed by the first accepted PWM, STOP or PING, and is not fed by
// lines that get ERR.
//
// No dynamic allocation: one static line buffer, one static reply buffer.
// Plain C++ (functions defined before use) so that rig/arduino/host-test can compile it on a PC.

#include <Arduino.h>
#include <Wire.h>

// ---------------------------------------------------------------------------------------------
// Wiring: the only table to edit for another board layout.
// Channel p = 4 * row + col (the twin's patch index). Each H-bridge takes a PWM input (from the
// PCA9685 output below) and a direction input (from the Mega pin below).
static const uint8_t N_CHANNELS = 16;
static const uint8_t PCA_OUTPUT[N_CHANNELS] = {0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15};
static const uint8_t DIR_PIN[N_CHANNELS] = {22, 23, 24, 25, 26, 27, 28, 29,
                                            30, 31, 32, 33, 34, 35, 36, 37};
static const uint8_t DIR_LEVEL_HEAT = HIGH; // level of a direction pin when u > 0 (heats the plate)
static const int8_t PCA_OE_PIN = 7;         // PCA9685 /OE (active low); -1 if /OE is tied to GND
static const uint8_t PCA_ADDRESS = 0x40;    // PCA9685 with A0..A5 open
// I2C: Mega SDA = pin 20, SCL = pin 21 (fixed by the board).
// ---------------------------------------------------------------------------------------------

static const char FIRMWARE[] = "phelp-actuators-1.0";
static const uint32_t BAUD = 115200;
static const uint32_t WATCHDOG_MS = 2000;
static const int16_t U_MAX = 4000;
static const uint16_t LINE_MAX = 256; // bytes per line including the '\n' (spec)

// PCA9685 registers (NXP PCA9685 datasheet rev. 4, section 7.3).
static const uint8_t REG_MODE1 = 0x00;
static const uint8_t REG_MODE2 = 0x01;
static const uint8_t REG_LED0_ON_L = 0x06; // LEDn_ON_L = 0x06 + 4n, then ON_H, OFF_L, OFF_H
static const uint8_t REG_ALL_LED_OFF_H = 0xFD;
static const uint8_t REG_PRE_SCALE = 0xFE;
static const uint8_t MODE1_RESTART = 0x80, MODE1_AI = 0x20, MODE1_SLEEP = 0x10;
static const uint8_t MODE2_OUTDRV = 0x04; // totem-pole outputs (drive the bridge inputs directly)
static const uint8_t LED_FULL = 0x10;     // bit 4 of LEDn_ON_H / LEDn_OFF_H: full on / full off
// PWM frequency = 25 MHz / (4096 * (PRE_SCALE + 1)) (datasheet eq. 1): 5 gives 1017 Hz.
static const uint8_t PRESCALE_1KHZ = 5;

static int16_t applied[N_CHANNELS]; // commands now on the outputs
static uint32_t lastCommandMs;      // time of the last accepted PWM, STOP or PING
static bool watchdogArmed;          // false once WATCHDOG was sent for the current silence

// ---- replies ---------------------------------------------------------------------------------
static char out[160]; // longest reply: APPLIED with a 10-digit clock and 16 five-char values
static uint8_t outLen;

static void putStr(const char *s) {
  while (*s != '\0' && outLen < sizeof(out) - 1) out[outLen++] = *s++;
}
static void putU32(uint32_t v) {
  char digits[10];
  uint8_t n = 0;
  do {
    digits[n++] = (char)('0' + v % 10);
    v /= 10;
  } while (v != 0);
  while (n > 0 && outLen < sizeof(out) - 1) out[outLen++] = digits[--n];
}
static void putI16(int16_t v) {
  if (v < 0) putStr("-");
  putU32((uint32_t)(v < 0 ? -(int32_t)v : (int32_t)v));
}
static void sendLine() {
  out[outLen++] = '\n';
  Serial.write((const uint8_t *)out, outLen);
  outLen = 0;
}
static void replySeq(const char *verb, uint32_t seq) { // "OK 7", "ERR 0", then more or sendLine()
  putStr(verb);
  putStr(" ");
  putU32(seq);
}
static void sendApplied() {
  putStr("APPLIED ");
  putU32(millis());
  for (uint8_t p = 0; p < N_CHANNELS; p++) {
    putStr(" ");
    putI16(applied[p]);
  }
  sendLine();
}

// ---- PCA9685 ---------------------------------------------------------------------------------
static bool pcaWrite(uint8_t reg, const uint8_t *data, uint8_t n) {
  Wire.beginTransmission(PCA_ADDRESS);
  Wire.write(reg);
  Wire.write(data, n);
  return Wire.endTransmission() == 0;
}
static bool pcaWrite1(uint8_t reg, uint8_t value) { return pcaWrite(reg, &value, 1); }

// |u| = 4000 is the PCA9685's full scale: 4095 counts, sent as "full on" (100 % duty, bit 4 of
// LEDn_ON_H) rather than 4095/4096. Counts in between: round(|u| * 4095 / 4000).
static bool pcaSetDuty(uint8_t output, uint16_t counts) {
  uint8_t r[4] = {0, 0, 0, 0}; // ON_L, ON_H, OFF_L, OFF_H; the pulse starts at count 0
  if (counts == 0) {
    r[3] = LED_FULL;
  } else if (counts >= 4095) {
    r[1] = LED_FULL;
  } else {
    r[2] = (uint8_t)(counts & 0xFF);
    r[3] = (uint8_t)(counts >> 8);
  }
  return pcaWrite((uint8_t)(REG_LED0_ON_L + 4 * output), r, 4);
}
static uint16_t dutyCounts(int16_t u) {
  uint32_t mag = (uint32_t)(u < 0 ? -(int32_t)u : (int32_t)u);
  return (uint16_t)((mag * 4095UL + (uint32_t)U_MAX / 2) / (uint32_t)U_MAX);
}

static bool pcaInit() {
  bool ok = pcaWrite1(REG_MODE1, MODE1_SLEEP | MODE1_AI); // PRE_SCALE is writable only asleep
  ok = pcaWrite1(REG_PRE_SCALE, PRESCALE_1KHZ) && ok;
  ok = pcaWrite1(REG_MODE2, MODE2_OUTDRV) && ok;
  ok = pcaWrite1(REG_ALL_LED_OFF_H, LED_FULL) && ok; // every output full off before waking
  ok = pcaWrite1(REG_MODE1, MODE1_AI) && ok;         // wake; oscillator needs 500 us
  delay(1);
  ok = pcaWrite1(REG_MODE1, MODE1_RESTART | MODE1_AI) && ok;
  for (uint8_t p = 0; p < N_CHANNELS; p++) ok = pcaSetDuty(PCA_OUTPUT[p], 0) && ok;
  return ok;
}

static bool pcaDirty; // the PCA9685 may not hold `applied` (a write failed): rewrite every channel

static void setOutputsEnabled(bool on) {
  if (PCA_OE_PIN >= 0) digitalWrite((uint8_t)PCA_OE_PIN, on ? LOW : HIGH);
}

// Drives the outputs to `u` and records them in `applied`. Only changed channels are written;
// on a sign change the bridge is switched off before its direction flips. If the PCA9685 does
// not acknowledge, every output is forced off (ALL_LED full off, and /OE high when wired, until
// a later apply() succeeds), `applied` becomes all 0, and false is returned.
static bool apply(const int16_t *u) {
  bool ok = true;
  for (uint8_t p = 0; p < N_CHANNELS && ok; p++) {
    if (u[p] == applied[p] && !pcaDirty) continue;
    if ((u[p] < 0 && applied[p] > 0) || (u[p] > 0 && applied[p] < 0)) {
      ok = pcaSetDuty(PCA_OUTPUT[p], 0);
    }
    if (u[p] != 0) digitalWrite(DIR_PIN[p], u[p] > 0 ? DIR_LEVEL_HEAT : !DIR_LEVEL_HEAT);
    ok = ok && pcaSetDuty(PCA_OUTPUT[p], dutyCounts(u[p]));
    if (ok) applied[p] = u[p];
  }
  if (!ok) {
    pcaWrite1(REG_ALL_LED_OFF_H, LED_FULL);
    for (uint8_t p = 0; p < N_CHANNELS; p++) applied[p] = 0;
  }
  pcaDirty = !ok;
  setOutputsEnabled(ok);
  return ok;
}

// Applies `u`, answers OK (or ERR i2c_error) to `seq`, then APPLIED if the outputs changed.
static void setAndReply(uint32_t seq, const int16_t *u) {
  int16_t before[N_CHANNELS];
  memcpy(before, applied, sizeof(applied));
  bool ok = apply(u);
  replySeq(ok ? "OK" : "ERR", seq);
  if (!ok) putStr(" i2c_error");
  sendLine();
  if (memcmp(before, applied, sizeof(applied)) != 0) sendApplied();
}

// WATCHDOG (then APPLIED zeros if the outputs were not 0) once the host has been silent for
// WATCHDOG_MS since the last accepted PWM, STOP or PING; once per silence. Wrap-safe.
static void watchdogTick() {
  if (!watchdogArmed || (uint32_t)(millis() - lastCommandMs) < WATCHDOG_MS) return;
  watchdogArmed = false;
  static const int16_t zeros[N_CHANNELS] = {0};
  int16_t before[N_CHANNELS];
  memcpy(before, applied, sizeof(applied));
  apply(zeros); // on an I2C failure apply() has forced the outputs off anyway
  putStr("WATCHDOG ");
  putU32(millis());
  sendLine();
  if (memcmp(before, applied, sizeof(applied)) != 0) sendApplied();
}

// ---- parsing ---------------------------------------------------------------------------------
// Tokens are separated by runs of spaces or tabs. Cuts the next token out of `*p` (NUL-terminates
// it), advances `*p` past it, and returns it, or NULL at the end of the line.
static char *nextToken(char **p) {
  char *s = *p;
  while (*s == ' ' || *s == '\t') s++;
  if (*s == '\0') return NULL;
  char *start = s;
  while (*s != '\0' && *s != ' ' && *s != '\t') s++;
  if (*s != '\0') *s++ = '\0';
  *p = s;
  return start;
}

// seq: decimal digits only, 0..4294967295.
static bool parseU32(const char *s, uint32_t *v) {
  uint32_t x = 0;
  if (*s == '\0') return false;
  for (; *s != '\0'; s++) {
    if (*s < '0' || *s > '9') return false;
    uint8_t d = (uint8_t)(*s - '0');
    if (x > 429496729UL || (x == 429496729UL && d > 5)) return false;
    x = x * 10 + d;
  }
  *v = x;
  return true;
}

// A command value: optional '-', then digits (no '+', as the emulator). Returns false if it is
// not an integer; an integer of any length outside -4000..4000 sets *inRange to false (it is
// well-formed, but refused).
static bool parseCommand(const char *s, int16_t *v, bool *inRange) {
  bool neg = (*s == '-');
  if (neg) s++;
  if (*s == '\0') return false;
  int32_t mag = 0;
  for (; *s != '\0'; s++) {
    if (*s < '0' || *s > '9') return false;
    if (mag <= U_MAX) mag = mag * 10 + (*s - '0'); // stops growing once out of range
  }
  *inRange = (mag <= U_MAX);
  *v = (int16_t)(*inRange ? (neg ? -mag : mag) : 0);
  return true;
}

static void replyErr0(const char *reason) {
  putStr("ERR 0 ");
  putStr(reason);
  sendLine();
}
static void replyMalformed() { replyErr0("malformed"); }

static void handleLine(char *line) {
  char *rest = line;
  char *verb = nextToken(&rest);
  if (verb == NULL) return replyMalformed(); // empty line
  bool isPwm = strcmp(verb, "PWM") == 0;
  if (!isPwm && strcmp(verb, "PING") != 0 && strcmp(verb, "STOP") != 0) return replyErr0("unknown_verb");
  char *seqTok = nextToken(&rest);
  uint32_t seq;
  if (seqTok == NULL || !parseU32(seqTok, &seq)) return replyMalformed();

  if (!isPwm) { // PING or STOP
    if (nextToken(&rest) != NULL) return replyMalformed();
    lastCommandMs = millis();
    watchdogArmed = true;
    if (verb[0] == 'P') {
      replySeq("PONG", seq);
      putStr(" ");
      putU32(lastCommandMs);
      sendLine();
    } else {
      static const int16_t zeros[N_CHANNELS] = {0};
      setAndReply(seq, zeros);
    }
  } else {
    int16_t u[N_CHANNELS];
    bool allInRange = true;
    for (uint8_t p = 0; p < N_CHANNELS; p++) {
      char *tok = nextToken(&rest);
      bool inRange = true;
      if (tok == NULL || !parseCommand(tok, &u[p], &inRange)) return replyMalformed();
      allInRange = allInRange && inRange;
    }
    if (nextToken(&rest) != NULL) return replyMalformed();
    if (!allInRange) { // refused: nothing changes, the watchdog is not fed
      replySeq("ERR", seq);
      putStr(" out_of_range");
      return sendLine();
    }
    lastCommandMs = millis();
    watchdogArmed = true;
    setAndReply(seq, u);
  }
}

// ---- line assembly ---------------------------------------------------------------------------
static char line[LINE_MAX]; // up to LINE_MAX - 1 bytes before the '\n', then the NUL
static uint16_t lineLen;
static bool lineTooLong; // the current line overflowed: drop bytes until the next '\n'

// True if s[0..n) is valid UTF-8 (what the emulator's String::from_utf8 accepts: no overlong
// forms, no surrogates, nothing above U+10FFFF).
static bool validUtf8(const uint8_t *s, uint16_t n) {
  for (uint16_t i = 0; i < n;) {
    uint8_t c = s[i], len, lo = 0x80, hi = 0xBF;
    if (c < 0x80) {
      i++;
      continue;
    } else if (c >= 0xC2 && c <= 0xDF) {
      len = 2;
    } else if (c >= 0xE0 && c <= 0xEF) {
      len = 3;
      if (c == 0xE0) lo = 0xA0;
      if (c == 0xED) hi = 0x9F;
    } else if (c >= 0xF0 && c <= 0xF4) {
      len = 4;
      if (c == 0xF0) lo = 0x90;
      if (c == 0xF4) hi = 0x8F;
    } else {
      return false;
    }
    if ((uint16_t)(n - i) < len || s[i + 1] < lo || s[i + 1] > hi) return false;
    for (uint8_t k = 2; k < len; k++)
      if (s[i + k] < 0x80 || s[i + k] > 0xBF) return false;
    i = (uint16_t)(i + len);
  }
  return true;
}

// An overlong line is answered once, as soon as its 256th byte arrives without a '\n' (a '\r'
// counts), and dropped up to the next '\n', where reading resumes. The watchdog runs before
// every answer, so WATCHDOG always precedes the reply to a line that came too late.
static void feedByte(char c) {
  if (c == '\n') {
    if (!lineTooLong) {
      if (lineLen > 0 && line[lineLen - 1] == '\r') lineLen--;
      watchdogTick();
      if (!validUtf8((const uint8_t *)line, lineLen)) {
        replyErr0("not_utf8");
      } else {
        line[lineLen] = '\0';
        handleLine(line);
      }
    }
    lineLen = 0;
    lineTooLong = false;
  } else if (!lineTooLong) {
    if (lineLen < LINE_MAX - 1) {
      line[lineLen++] = (c == '\0') ? '\x01' : c; // a NUL is a token byte, not an end of string
    } else {
      lineTooLong = true;
      watchdogTick();
      replyErr0("too_long");
    }
  }
}

// ---- Arduino entry points --------------------------------------------------------------------
void setup() {
  if (PCA_OE_PIN >= 0) pinMode((uint8_t)PCA_OE_PIN, OUTPUT);
  setOutputsEnabled(false); // until the PCA9685 holds known values
  for (uint8_t p = 0; p < N_CHANNELS; p++) {
    pinMode(DIR_PIN[p], OUTPUT);
    digitalWrite(DIR_PIN[p], DIR_LEVEL_HEAT);
    applied[p] = 0;
  }
  Wire.begin();
  Wire.setClock(400000);
#if defined(WIRE_HAS_TIMEOUT)
  Wire.setWireTimeout(5000, true); // a hung bus returns an error instead of blocking forever
#endif
  pcaDirty = !pcaInit(); // if the board did not answer, /OE stays high until a PWM gets through
  setOutputsEnabled(!pcaDirty);

  Serial.begin(BAUD); // 8N1 is the default frame
  putStr("HELLO ");
  putStr(FIRMWARE);
  putStr(" ");
  putU32(N_CHANNELS);
  sendLine();
  // The watchdog arms with the first PWM, STOP or PING: until then the outputs are already 0.
  watchdogArmed = false;
}

void loop() {
  while (Serial.available() > 0) feedByte((char)Serial.read());
  watchdogTick();
}
