// Fire table firmware (Arduino Uno, ATmega328P @ 16 MHz).
//
// Five fires, three LEDs each (15 LEDs on two daisy-chained 74HC595s), ten buttons (human and
// robot, fires A-E), and one framed ASCII line protocol to the host:
//
//   <seq> <CMD> <arg> ...*<CRC>\n
//
// fields separated by single spaces, seq decimal 0-255, CRC = four upper-case hex digits of
// CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF) over every byte before the '*', at most 48 bytes
// including the '\n'. Host requests carry seq 1-255 and every reply echoes it; seq 0 is the
// board's own (BOOT, NAK). The MDP on the host is the authority on state: the board shows it and
// reports presses. See ../README.md for the command table and the wiring.
//
// Protocol 2: a boot id (four upper-case hex digits) that changes on every reset ends every
// HELLO reply, PONG, levels ACK, BTN and BOOT, so the host sees a restart in the first frame
// after it; the host's "<n> ACK <id>" acknowledges event n of boot <id> only. A host that says
// HELLO 1 gets version-1 frames (no id) until the next reset or HELLO.
//
// Every time comparison below is `(uint32_t)(now - then) >= interval` with one `now` taken per
// loop pass, so it is safe across the millis() wrap (every 49.7 days) and never underflows.

#include <Arduino.h>
#include <string.h>
#include <avr/eeprom.h>
#include <avr/wdt.h>
#include <util/crc16.h>

#include "config.h"

// ---------------------------------------------------------------------------------------------
// State

static uint8_t levels[FT_NFIRES];  // intensity per fire, 0-4 (4 = burned out: no lights)
static bool failsafe = true;       // LEDs forced off: no valid frame yet, or none for 3 s
static uint32_t lastFrameMs;       // when the last valid host frame arrived
static uint16_t shownPattern = 0xFFFF;  // what the 595s latched last (0xFFFF: not yet written)

static const uint8_t buttonPins[FT_NBUTTONS] = FT_BUTTON_PINS;
static uint16_t buttonStable;     // debounced state, bit i set = button i pressed
static uint16_t buttonRaw;        // last raw reading
static uint32_t buttonRawSince[FT_NBUTTONS];

struct Pending {
  uint8_t n;         // event number, 1-255
  uint8_t button;    // 0-9
  uint32_t sentMs;   // last (re)send
};
static Pending pending[FT_PENDING_MAX];
static uint8_t pendingCount;
static uint8_t nextEvent = 1;

static uint16_t bootId;           // new at every boot (see setup)
static uint8_t speaking = FT_PROTOCOL;  // the version the host asked for (HELLO); reset: newest

static char rx[FT_FRAME_MAX];  // current line, without its '\n'
static uint8_t rxLen;
static bool rxOverlong;

// ---------------------------------------------------------------------------------------------
// Transmit: build a frame body in tx, then append *CRC\n and write it.

static char tx[FT_FRAME_MAX];
static uint8_t txLen;

static uint16_t crc16(const char *p, uint8_t n) {
  uint16_t crc = 0xFFFF;
  while (n--) crc = _crc_xmodem_update(crc, (uint8_t)*p++);
  return crc;
}

static void txChar(char c) {
  if (txLen < FT_FRAME_MAX - 6) tx[txLen++] = c;  // room is always left for *CRC\n
}

static void txStr(const char *s) {
  while (*s) txChar(*s++);
}

static void txNum(uint32_t v) {
  char digits[11];
  ultoa(v, digits, 10);
  txStr(digits);
}

static void txBegin(uint8_t seq, const char *cmd) {
  txLen = 0;
  txNum(seq);
  txChar(' ');
  txStr(cmd);
}

static const char hexDigits[] = "0123456789ABCDEF";

static void txHex16(uint16_t v) {
  for (int8_t shift = 12; shift >= 0; shift -= 4) txChar(hexDigits[(v >> shift) & 0xF]);
}

static void txBootId() {  // " XXXX" at the end of a board frame, from protocol 2 on
  if (speaking < 2) return;
  txChar(' ');
  txHex16(bootId);
}

static void txSend() {
  uint16_t crc = crc16(tx, txLen);
  tx[txLen++] = '*';
  for (int8_t shift = 12; shift >= 0; shift -= 4) tx[txLen++] = hexDigits[(crc >> shift) & 0xF];
  tx[txLen++] = '\n';
  Serial.write((const uint8_t *)tx, txLen);
}

static void sendNak(const char *why) {
  txBegin(0, "NAK ");
  txStr(why);
  txSend();
}

static void sendLevels(uint8_t seq) {  // <seq> ACK <ddddd> [<boot id>]
  txBegin(seq, "ACK ");
  for (uint8_t f = 0; f < FT_NFIRES; f++) txChar('0' + levels[f]);
  txBootId();
  txSend();
}

static void sendButton(const Pending &e) {  // <n> BTN <H|R> <fire> [<boot id>]
  txBegin(e.n, "BTN ");
  txChar(e.button < FT_NFIRES ? 'H' : 'R');
  txChar(' ');
  txChar('0' + e.button % FT_NFIRES);
  txBootId();
  txSend();
}

// ---------------------------------------------------------------------------------------------
// LEDs: LED i = fire (i / 3), light (i % 3) is bit i of a 16-bit word; bits 0-7 are QA-QH of
// the first 595, bits 8-14 QA-QG of the second (its QH is unused). Shifted MSB first, so bit 15
// goes in first and ends up in the second chip's QH.

static uint16_t ledPattern() {
  uint16_t w = 0;
  if (failsafe) return 0;
  for (uint8_t f = 0; f < FT_NFIRES; f++) {
    uint8_t lights = levels[f] >= 4 ? 0 : levels[f];  // 4 = burned out: dark
    for (uint8_t k = 0; k < lights; k++) w |= (uint16_t)1 << (f * FT_LIGHTS_PER_FIRE + k);
  }
  return w;
}

static void showLeds() {
  uint16_t w = ledPattern();
  if (w == shownPattern) return;
  digitalWrite(FT_PIN_SR_LATCH, LOW);
  shiftOut(FT_PIN_SR_DATA, FT_PIN_SR_CLOCK, MSBFIRST, (uint8_t)(w >> 8));
  shiftOut(FT_PIN_SR_DATA, FT_PIN_SR_CLOCK, MSBFIRST, (uint8_t)w);
  digitalWrite(FT_PIN_SR_LATCH, HIGH);  // rising edge copies the shift registers to the outputs
  digitalWrite(FT_PIN_SR_LATCH, LOW);
  shownPattern = w;
}

// ---------------------------------------------------------------------------------------------
// Receive

static int8_t hexDigit(char c) {  // upper-case only, as the protocol says
  if (c >= '0' && c <= '9') return c - '0';
  if (c >= 'A' && c <= 'F') return c - 'A' + 10;
  return -1;
}

// A decimal number without sign or leading zeros, at most maxValue; false if malformed.
static bool parseNumber(const char *s, uint32_t maxValue, uint32_t *out) {
  uint32_t v = 0;
  uint8_t n = 0;
  if (s[0] == '0' && s[1] != '\0') return false;
  for (; *s; s++, n++) {
    if (*s < '0' || *s > '9' || n >= 10) return false;
    v = v * 10 + (uint32_t)(*s - '0');
    if (v > maxValue) return false;
  }
  if (n == 0) return false;
  *out = v;
  return true;
}

static bool isLevel(const char *s) {  // one digit 0-4
  return s[0] >= '0' && s[0] <= '4' && s[1] == '\0';
}

static bool parseHex16(const char *s, uint16_t *out) {  // exactly four upper-case hex digits
  uint16_t v = 0;
  for (uint8_t i = 0; i < 4; i++) {
    int8_t d = hexDigit(s[i]);
    if (d < 0) return false;
    v = (uint16_t)(v << 4) | (uint8_t)d;
  }
  if (s[4] != '\0') return false;
  *out = v;
  return true;
}

static void removePending(uint8_t n) {
  for (uint8_t i = 0; i < pendingCount; i++) {
    if (pending[i].n == n) {
      memmove(&pending[i], &pending[i + 1], (pendingCount - i - 1) * sizeof(Pending));
      pendingCount--;
      return;
    }
  }
}

#define MAX_TOKENS 5

// One complete line (without '\n'). Replies, updates state; returns true for an accepted frame.
static bool handleLine(char *line, uint8_t len) {
  // Framing and CRC: <body>*XXXX
  if (len < 6 || line[len - 5] != '*') {
    sendNak("CRC");
    return false;
  }
  uint16_t want = 0;
  for (uint8_t i = len - 4; i < len; i++) {
    int8_t d = hexDigit(line[i]);
    if (d < 0) {
      sendNak("CRC");
      return false;
    }
    want = (uint16_t)(want << 4) | (uint8_t)d;
  }
  uint8_t bodyLen = len - 5;
  if (crc16(line, bodyLen) != want) {
    sendNak("CRC");
    return false;
  }
  line[bodyLen] = '\0';

  // Tokens, separated by single spaces (an empty token is a malformed field).
  char *tok[MAX_TOKENS];
  uint8_t ntok = 0;
  char *start = line;
  for (char *p = line;; p++) {
    if (*p == ' ' || *p == '\0') {
      bool end = *p == '\0';
      *p = '\0';
      if (ntok < MAX_TOKENS) tok[ntok] = start;
      ntok++;
      if (end) break;
      start = p + 1;
    }
  }

  uint32_t seq = 0;
  // host requests use seq 1-255; a lone seq is a malformed frame, not an unknown command
  if (ntok < 2 || !parseNumber(tok[0], 255, &seq) || seq == 0) {
    sendNak("ARG");
    return false;
  }
  const char *cmd = tok[1];
  uint32_t value;

  if (strcmp(cmd, "HELLO") == 0) {
    if (ntok != 3 || !parseNumber(tok[2], 65535, &value)) {
      sendNak("ARG");
      return false;
    }
    speaking = value < 1 ? 1 : value > FT_PROTOCOL ? FT_PROTOCOL : (uint8_t)value;
    txBegin((uint8_t)seq, "HELLO ");
    txNum(speaking);
    txChar(' ');
    txStr(FT_FW_VERSION);
    txChar(' ');
    txNum(FT_NFIRES);
    txBootId();
    txSend();
  } else if (strcmp(cmd, "ALL") == 0) {
    if (ntok != 3 || strlen(tok[2]) != FT_NFIRES) {
      sendNak("ARG");
      return false;
    }
    for (uint8_t f = 0; f < FT_NFIRES; f++) {
      if (tok[2][f] < '0' || tok[2][f] > '4') {
        sendNak("ARG");
        return false;
      }
    }
    for (uint8_t f = 0; f < FT_NFIRES; f++) levels[f] = tok[2][f] - '0';
    sendLevels((uint8_t)seq);
  } else if (strcmp(cmd, "SET") == 0) {
    if (ntok != 4 || !isLevel(tok[2]) || !isLevel(tok[3])) {
      sendNak("ARG");
      return false;
    }
    levels[tok[2][0] - '0'] = tok[3][0] - '0';
    sendLevels((uint8_t)seq);
  } else if (strcmp(cmd, "PING") == 0) {
    if (ntok != 2) {
      sendNak("ARG");
      return false;
    }
    txBegin((uint8_t)seq, "PONG ");
    txNum(millis());
    txBootId();
    txSend();
  } else if (strcmp(cmd, "ACK") == 0) {  // the host acknowledges BTN event <seq>; no reply
    uint16_t ackedBoot;
    if (ntok == 3 && parseHex16(tok[2], &ackedBoot)) {
      if (ackedBoot == bootId) removePending((uint8_t)seq);  // else an event of an earlier boot
    } else if (ntok == 2) {
      removePending((uint8_t)seq);
    } else {
      sendNak("ARG");
      return false;
    }
  } else {
    sendNak("CMD");
    return false;
  }
  return true;
}

static void pollSerial(uint32_t now) {
  while (Serial.available() > 0) {
    char c = (char)Serial.read();
    if (c != '\n') {
      if (rxLen < FT_FRAME_MAX - 1) rx[rxLen++] = c;
      else rxOverlong = true;
      continue;
    }
    bool accepted = false;
    if (rxOverlong) sendNak("CRC");  // longer than 48 bytes: not a frame
    else if (rxLen > 0) accepted = handleLine(rx, rxLen);  // an empty line is ignored
    rxLen = 0;
    rxOverlong = false;
    if (accepted) {
      lastFrameMs = now;
      failsafe = false;  // the host speaks: show its state again
    }
  }
}

// ---------------------------------------------------------------------------------------------
// Buttons: a raw level must hold FT_DEBOUNCE_MS before it becomes the debounced state; each
// press (released -> pressed) becomes one BTN event, resent until the host acknowledges it.

static void pollButtons(uint32_t now) {
  for (uint8_t i = 0; i < FT_NBUTTONS; i++) {
    uint16_t bit = (uint16_t)1 << i;
    bool raw = digitalRead(buttonPins[i]) == LOW;  // pull-up: pressed reads LOW
    if (raw != ((buttonRaw & bit) != 0)) {
      buttonRaw ^= bit;
      buttonRawSince[i] = now;
      continue;
    }
    if (raw == ((buttonStable & bit) != 0)) continue;
    if ((uint32_t)(now - buttonRawSince[i]) < FT_DEBOUNCE_MS) continue;
    buttonStable ^= bit;
    if (!raw || pendingCount >= FT_PENDING_MAX) continue;  // a release, or no room: no event
    Pending &e = pending[pendingCount++];
    e.n = nextEvent;
    e.button = i;
    e.sentMs = now - FT_RESEND_MS;  // due at once: sendPending() sends it on this pass
    nextEvent = nextEvent == 255 ? 1 : nextEvent + 1;
  }
}

// Send the events that are due (new, or unacknowledged for 200 ms) as far as the transmit buffer
// has room without blocking, so that a burst never stalls the loop and the 64-byte receive buffer
// (the host's ACKs) keeps being drained. What does not fit goes out on a later pass.
static void sendPending(uint32_t now) {
  for (uint8_t i = 0; i < pendingCount; i++) {
    if ((uint32_t)(now - pending[i].sentMs) >= FT_RESEND_MS) {
      if (Serial.availableForWrite() < 22) return;  // "255 BTN H 4 XXXX*XXXX\n": 22 bytes
      pending[i].sentMs = now;
      sendButton(pending[i]);
    }
  }
}

// ---------------------------------------------------------------------------------------------
// Boot id: the EEPROM counter plus one, so consecutive boots never repeat an id (for 65,535
// boots); a blank EEPROM (0xFFFF) is seeded from noise, so two boards rarely share a sequence.
// 0xFFFF itself is never stored (it marks blank).

static uint16_t noiseSeed() {
  static const uint8_t pins[] = FT_NOISE_PINS;
  uint16_t seed = (uint16_t)micros();
  for (uint8_t round = 0; round < 8; round++) {
    for (uint8_t i = 0; i < sizeof(pins); i++) {
      uint16_t a = (uint16_t)analogRead(pins[i]);  // floating input: its low bits are noise
      seed = (uint16_t)((seed << 3) | (seed >> 13)) ^ a ^ (uint16_t)(TCNT0 << 8);
    }
  }
  return seed;
}

static uint16_t nextBootId() {
  uint16_t stored = eeprom_read_word((uint16_t *)FT_EEPROM_BOOT_ID);
  uint16_t id = stored == 0xFFFF ? noiseSeed() : (uint16_t)(stored + 1);
  if (id == 0xFFFF) id = 0;
  eeprom_update_word((uint16_t *)FT_EEPROM_BOOT_ID, id);
  if (eeprom_read_word((uint16_t *)FT_EEPROM_BOOT_ID) != id) {  // worn out: fresh noise at least
    id = (uint16_t)(noiseSeed() ^ stored);
  }
  return id;
}

// ---------------------------------------------------------------------------------------------

void setup() {
  wdt_enable(WDTO_1S);  // a hung loop resets the board, and setup() clears the LEDs
  // The 595s keep their latches through a reset of the Uno: clear them first.
  pinMode(FT_PIN_SR_DATA, OUTPUT);
  pinMode(FT_PIN_SR_CLOCK, OUTPUT);
  pinMode(FT_PIN_SR_LATCH, OUTPUT);
  digitalWrite(FT_PIN_SR_CLOCK, LOW);
  digitalWrite(FT_PIN_SR_LATCH, LOW);
  showLeds();

  // A button already held at power-up is taken as the starting state: no event until it is
  // released and pressed again.
  for (uint8_t i = 0; i < FT_NBUTTONS; i++) pinMode(buttonPins[i], INPUT_PULLUP);
  delayMicroseconds(10);  // let the pull-ups charge the lines
  uint32_t now = millis();
  for (uint8_t i = 0; i < FT_NBUTTONS; i++) {
    if (digitalRead(buttonPins[i]) == LOW) buttonRaw |= (uint16_t)1 << i;
    buttonRawSince[i] = now;
  }
  buttonStable = buttonRaw;

  bootId = nextBootId();
  speaking = FT_PROTOCOL;

  Serial.begin(FT_BAUD);
  txBegin(0, "BOOT ");  // a hint only: the host may have missed it
  txNum(FT_PROTOCOL);
  txChar(' ');
  txStr(FT_FW_VERSION);
  txBootId();
  txSend();
}

void loop() {
  wdt_reset();
  uint32_t now = millis();  // one reading per pass; every timestamp below is this value
  pollSerial(now);
  pollButtons(now);
  sendPending(now);
  if (!failsafe && (uint32_t)(now - lastFrameMs) >= FT_FAILSAFE_MS) failsafe = true;
  showLeds();
}
