// Fire table firmware: pins, sizes and timings. See ../README.md for the wiring table.
#ifndef FIRE_TABLE_CONFIG_H
#define FIRE_TABLE_CONFIG_H

#include <stdint.h>

#define FT_PROTOCOL 2          // newest protocol version spoken (2: boot ids); a HELLO 1 gets 1
#define FT_FW_VERSION "2.0.0"  // firmware version: one token, no spaces
#define FT_NFIRES 5
#define FT_LIGHTS_PER_FIRE 3
#define FT_BAUD 115200

// 74HC595 chain (two chips, daisy-chained QH' -> SER). The SPI pins are used so that a later
// version may switch to hardware SPI without rewiring.
#define FT_PIN_SR_DATA 11   // SER (pin 14) of the first 595          (PB3)
#define FT_PIN_SR_LATCH 10  // RCLK (pin 12) of both 595s             (PB2)
#define FT_PIN_SR_CLOCK 13  // SRCLK (pin 11) of both 595s            (PB5)

// Buttons, to GND, INPUT_PULLUP (pressed = LOW). Index 0-4: human fires A-E; 5-9: robot fires A-E.
#define FT_NBUTTONS 10
#define FT_BUTTON_PINS {2, 3, 4, 5, 6, 7, 8, 9, A0, A1}

// Protocol and timing.
#define FT_FRAME_MAX 48          // bytes per frame, including the terminating '\n'
#define FT_DEBOUNCE_MS 20        // a level must hold this long to count
#define FT_RESEND_MS 200         // unacknowledged BTN events are resent this often
#define FT_FAILSAFE_MS 3000      // no valid frame for this long: all LEDs off
#define FT_PENDING_MAX 16        // unacknowledged BTN events kept (further presses are dropped)

// Boot id (protocol 2): a 16-bit counter in EEPROM, stepped at every boot (one EEPROM write per
// boot; the cells last ~100,000), seeded from ADC and timer noise when the EEPROM is blank.
#define FT_EEPROM_BOOT_ID 0      // EEPROM address of the counter (2 bytes)
#define FT_NOISE_PINS {A2, A3, A4, A5}  // left unconnected: their ADC noise seeds the counter

#endif
