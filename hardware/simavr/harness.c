/*
 * simavr harness for the fire table firmware (hardware/firmware/fire_table).
 *
 *   harness [--no-throttle] [--mcu NAME] [--freq HZ] fire_table.elf
 *
 * Runs the compiled firmware on a simulated ATmega328P with UART0 bridged to a pty (libsimavr's
 * uart_pty), decodes the two daisy-chained 74HC595s from the data/clock/latch pins, and drives
 * the ten buttons. The first line on stdout is
 *
 *   PTY /dev/pts/N
 *
 * then one reply line per command read from stdin:
 *
 *   press H|R FIRE [MS]  -> OK ...      button down (held until release, or for MS simulated ms)
 *   release H|R FIRE     -> OK ...      button up
 *   tap H|R FIRE [MS]    -> OK ...      one press of MS (default 50) simulated ms, queued so that
 *                                       taps start in the order given (>= 5 ms apart) and a button
 *                                       is up >= 30 ms between its taps
 *   leds?                -> LEDS bbbbbbbbbbbbbbb   LED 0..14 (fire = i / 3), 1 = lit
 *   lights?              -> LIGHTS a b c d e       lit LEDs per fire
 *   time?                -> TIME <sim_us> <latches>
 *   millis VALUE         -> OK ...      overwrite the firmware's millis() counter (wrap tests)
 *   reset [quiet]        -> OK reset    reset the MCU (the 595s keep their latches, as on a board;
 *                                       the EEPROM keeps its bytes); quiet: the firmware's first
 *                                       line after it (its BOOT hint) never reaches the host
 *   corrupt rx|tx NTH [MASK] -> OK ...  XOR MASK (default 1) into the NTH byte (1 = next) that
 *                                       passes host->board (rx) or board->host (tx)
 *   mute / unmute        -> OK ...      hang the firmware (simulation stopped, host bytes
 *                                       discarded, LEDs as they are) / resume it
 *   lose_acks N          -> OK ...      the next N "<n> ACK [<id>]" lines from the host never arrive
 *   duplicate N          -> OK ...      every BTN line the board sends goes out N times
 *   inject HEX           -> OK ...      raw bytes to the host (at the next line boundary)
 *   quit                 -> exits (so does end of stdin)
 *
 * Anything else gets "ERR ...". Everything runs on one thread (the simulation loop polls stdin),
 * apart from uart_pty's own pty thread. The simulation is throttled to real time: simulated time
 * never runs ahead of the wall clock; if the host is too slow it falls behind (lag capped at
 * 50 ms, so it never sprints to catch up). Pin map: keep in step with firmware/fire_table/config.h.
 */
#define _GNU_SOURCE
#include <errno.h>
#include <poll.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <unistd.h>

#include "avr_ioport.h"
#include "avr_uart.h"
#include "sim_avr.h"
#include "sim_elf.h"
#include "sim_irq.h"
#include "parts/uart_pty.h"

DEFINE_FIFO(uint8_t, uart_pty_fifo); /* static accessors for uart_pty's fifos */

#define NFIRES 5
#define NLEDS 15
#define NBUTTONS 10

/* 74HC595 pins (Arduino D11 = PB3 data, D13 = PB5 clock, D10 = PB2 latch). */
#define SR_PORT 'B'
#define SR_DATA_BIT 3
#define SR_CLOCK_BIT 5
#define SR_LATCH_BIT 2

/* Buttons: human A-E = D2-D6 (PD2-PD6), robot A-E = D7 (PD7), D8 (PB0), D9 (PB1), A0 (PC0), A1 (PC1). */
static const struct {
	char port;
	uint8_t bit;
} button_pins[NBUTTONS] = {
	{'D', 2}, {'D', 3}, {'D', 4}, {'D', 5}, {'D', 6},
	{'D', 7}, {'B', 0}, {'B', 1}, {'C', 0}, {'C', 1},
};

static avr_t *avr;
static uart_pty_t uart;
static elf_firmware_t firmware;

static avr_irq_t *button_irq[NBUTTONS];
static int button_pressed[NBUTTONS];

static uint16_t shift_reg;   /* the 16 stages of the two chained 595s; bit s = stage s */
static uint16_t latched;     /* storage registers = LED outputs */
static unsigned long latch_count;
static int data_level, clock_level, latch_level;

static uint16_t millis_addr;
static int have_millis;

/* ---- 74HC595 chain decoding ------------------------------------------------------------- */

static void sr_data_cb(avr_irq_t *irq, uint32_t value, void *param)
{
	(void)irq; (void)param;
	data_level = value & 1;
}

static void sr_clock_cb(avr_irq_t *irq, uint32_t value, void *param)
{
	(void)irq; (void)param;
	int v = value & 1;
	if (v && !clock_level) /* rising SRCLK: shift, SER into stage 0 (first chip's QA) */
		shift_reg = (uint16_t)((shift_reg << 1) | (uint16_t)data_level);
	clock_level = v;
}

static void sr_latch_cb(avr_irq_t *irq, uint32_t value, void *param)
{
	(void)irq; (void)param;
	int v = value & 1;
	if (v && !latch_level) { /* rising RCLK: storage registers take the shift stages */
		latched = shift_reg;
		latch_count++;
	}
	latch_level = v;
}

/* ---- buttons ------------------------------------------------------------------------------ */

/*
 * Drive a button pin. The port's "external" value is kept in step too: simavr re-raises an input
 * pin whose PORT bit is set (internal pull-up) on every write to that port, which would otherwise
 * release a held button as soon as the firmware touches another pin of the same port.
 */
static void apply_external(char port)
{
	avr_ioport_external_t ext = {.name = port, .mask = 0, .value = 0};
	for (int i = 0; i < NBUTTONS; i++) {
		if (button_pins[i].port != port)
			continue;
		ext.mask |= 1u << button_pins[i].bit;
		if (!button_pressed[i])
			ext.value |= 1u << button_pins[i].bit;
	}
	avr_ioctl(avr, AVR_IOCTL_IOPORT_SET_EXTERNAL(port), &ext);
}

static void set_button(int i, int pressed)
{
	button_pressed[i] = pressed;
	apply_external(button_pins[i].port);
	avr_raise_irq(button_irq[i], pressed ? 0 : 1); /* to GND when pressed, pulled up otherwise */
}

/* After a reset the PIN registers are cleared while the (filtered) IRQs keep their old value,
 * so force a notification with a change and back. */
static void reassert_buttons(void)
{
	for (int i = 0; i < NBUTTONS; i++) {
		int level = button_pressed[i] ? 0 : 1;
		apply_external(button_pins[i].port);
		avr_raise_irq(button_irq[i], !level);
		avr_raise_irq(button_irq[i], level);
	}
}

/* Button actions at given cycles (taps, timed releases), run by the main loop. */
#define MAX_ACTIONS 512
static struct {
	uint64_t cycle;
	int8_t button;
	int8_t pressed;
} actions[MAX_ACTIONS];
static int n_actions;
static uint64_t next_action = UINT64_MAX;
static uint64_t button_free_at[NBUTTONS]; /* cycle from which a new tap of the button may start */
static uint64_t last_tap_start;

static uint64_t ms_cycles(double ms)
{
	return (uint64_t)(ms * (double)avr->frequency / 1000.0);
}

static void update_next_action(void)
{
	next_action = UINT64_MAX;
	for (int i = 0; i < n_actions; i++)
		if (actions[i].cycle < next_action)
			next_action = actions[i].cycle;
}

static int schedule(uint64_t cycle, int button, int pressed)
{
	if (n_actions == MAX_ACTIONS)
		return -1;
	actions[n_actions].cycle = cycle;
	actions[n_actions].button = (int8_t)button;
	actions[n_actions].pressed = (int8_t)pressed;
	n_actions++;
	if (cycle < next_action)
		next_action = cycle;
	return 0;
}

static void cancel_actions(int button)
{
	int j = 0;
	for (int i = 0; i < n_actions; i++)
		if (actions[i].button != button)
			actions[j++] = actions[i];
	n_actions = j;
	update_next_action();
}

static void run_due_actions(void)
{
	/* in cycle order, so a release never overtakes its press */
	for (;;) {
		int best = -1;
		for (int i = 0; i < n_actions; i++)
			if (actions[i].cycle <= avr->cycle &&
			    (best < 0 || actions[i].cycle < actions[best].cycle))
				best = i;
		if (best < 0)
			break;
		set_button(actions[best].button, actions[best].pressed);
		actions[best] = actions[--n_actions];
	}
	update_next_action();
}

static int button_index(const char *side, const char *fire)
{
	char *end;
	long f = strtol(fire, &end, 10);
	if (*end || f < 0 || f >= NFIRES)
		return -1;
	if (strcmp(side, "H") == 0)
		return (int)f;
	if (strcmp(side, "R") == 0)
		return NFIRES + (int)f;
	return -1;
}

/* ---- UART filters: the bytes between uart_pty and the AVR's UART0 ----------------------- */

static avr_irq_t *uart_in_irq;  /* the AVR's UART0 input (host -> board) */
static uint64_t rx_count, tx_count;
#define MAX_CORRUPT 16
static struct {
	uint64_t at;
	uint8_t mask;
} corrupt_rx[MAX_CORRUPT], corrupt_tx[MAX_CORRUPT];
static int n_corrupt_rx, n_corrupt_tx;
static int muted;
static int lose_acks;
static int drop_tx_line; /* drop board -> host bytes up to the next '\n' (a lost BOOT hint) */
static int duplicate_copies = 1;
static uint8_t rx_line[64], tx_line[64];
static size_t rx_line_len, tx_line_len;
static uint8_t inject_buf[4096];
static size_t inject_len;

static uint8_t apply_corrupt(uint8_t byte, uint64_t index, int *n, __typeof__(corrupt_rx) list)
{
	for (int i = 0; i < *n; i++) {
		if (list[i].at == index) {
			byte ^= list[i].mask;
			list[i] = list[--*n];
			break;
		}
	}
	return byte;
}

static void to_host(uint8_t byte)
{
	avr_raise_irq(uart.irq + IRQ_UART_PTY_BYTE_IN, byte);
}

static int is_ack_line(const uint8_t *l, size_t n) /* "<digits> ACK[ XXXX]*XXXX\n" (v1, v2) */
{
	size_t i = 0;
	while (i < n && l[i] >= '0' && l[i] <= '9')
		i++;
	if (i == 0 || l[n - 1] != '\n')
		return 0;
	if (n == i + 10)
		return memcmp(l + i, " ACK*", 5) == 0;
	return n == i + 15 && memcmp(l + i, " ACK ", 5) == 0 && l[i + 9] == '*';
}

static int is_btn_line(const uint8_t *l, size_t n)
{
	size_t i = 0;
	while (i < n && l[i] >= '0' && l[i] <= '9')
		i++;
	return i > 0 && n > i + 5 && memcmp(l + i, " BTN ", 5) == 0 && l[n - 1] == '\n';
}

static void flush_inject(void)
{
	for (size_t i = 0; i < inject_len; i++)
		to_host(inject_buf[i]);
	inject_len = 0;
}

/* board -> host: every byte the firmware transmits */
static void tx_filter(avr_irq_t *irq, uint32_t value, void *param)
{
	(void)irq; (void)param;
	uint8_t byte = apply_corrupt((uint8_t)value, tx_count++, &n_corrupt_tx, corrupt_tx);
	if (drop_tx_line) {
		if (byte == '\n')
			drop_tx_line = 0;
		return;
	}
	to_host(byte);
	if (tx_line_len < sizeof(tx_line))
		tx_line[tx_line_len++] = byte;
	if (byte != '\n')
		return;
	if (duplicate_copies > 1 && is_btn_line(tx_line, tx_line_len))
		for (int c = 1; c < duplicate_copies; c++)
			for (size_t i = 0; i < tx_line_len; i++)
				to_host(tx_line[i]);
	tx_line_len = 0;
	flush_inject(); /* at a line boundary: injected bytes never split a frame */
}

static void rx_deliver(uint8_t byte)
{
	avr_raise_irq(uart_in_irq, byte);
}

/* host -> board: every byte uart_pty hands to the UART */
static void rx_filter(avr_irq_t *irq, uint32_t value, void *param)
{
	(void)irq; (void)param;
	if (muted)
		return;
	uint8_t byte = apply_corrupt((uint8_t)value, rx_count++, &n_corrupt_rx, corrupt_rx);
	if (!lose_acks) {
		rx_deliver(byte);
		return;
	}
	/* hold the line until it is complete, to drop it if it is an ACK */
	rx_line[rx_line_len++] = byte;
	if (byte == '\n' && is_ack_line(rx_line, rx_line_len)) {
		lose_acks--;
		rx_line_len = 0;
	} else if (byte == '\n' || rx_line_len == 48) {
		for (size_t i = 0; i < rx_line_len; i++)
			rx_deliver(rx_line[i]);
		rx_line_len = 0;
	}
}

static void connect_filters(void)
{
	avr_irq_t *src = avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUTPUT);
	uart_in_irq = avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_INPUT);
	/* undo uart_pty_connect's direct links, put the filters in between */
	avr_unconnect_irq(src, uart.irq + IRQ_UART_PTY_BYTE_IN);
	avr_unconnect_irq(uart.irq + IRQ_UART_PTY_BYTE_OUT, uart_in_irq);
	avr_irq_register_notify(src, tx_filter, NULL);
	avr_irq_register_notify(uart.irq + IRQ_UART_PTY_BYTE_OUT, rx_filter, NULL);
}

/* While muted nothing runs the UART's flush timer: drop what the host sends. */
static void drain_host_bytes(void)
{
	while (!uart_pty_fifo_isempty(&uart.pty.out))
		(void)uart_pty_fifo_read(&uart.pty.out);
}

static int hexval(int c)
{
	if (c >= '0' && c <= '9')
		return c - '0';
	if (c >= 'a' && c <= 'f')
		return c - 'a' + 10;
	if (c >= 'A' && c <= 'F')
		return c - 'A' + 10;
	return -1;
}

/* ---- millis() poke ---------------------------------------------------------------------- */

static void find_millis(void)
{
	for (uint32_t i = 0; i < firmware.symbolcount; i++) {
		const char *name = firmware.symbol[i]->symbol;
		/* LTO may suffix it (timer0_millis.lto_priv.0) */
		if (strncmp(name, "timer0_millis", 13) == 0 && (name[13] == 0 || name[13] == '.')) {
			uint32_t addr = firmware.symbol[i]->addr;
			if (addr >= 0x800000)
				addr -= 0x800000; /* data space in the ELF's address map */
			if (addr + 4 <= avr->ramend + 1u) {
				millis_addr = (uint16_t)addr;
				have_millis = 1;
			}
			return;
		}
	}
}

/* ---- commands ------------------------------------------------------------------------------ */

static double sim_us(void)
{
	return (double)avr->cycle * 1e6 / (double)avr->frequency;
}

static void reply(const char *fmt, ...) __attribute__((format(printf, 1, 2)));
static void reply(const char *fmt, ...)
{
	va_list ap;
	va_start(ap, fmt);
	vprintf(fmt, ap);
	va_end(ap);
	putchar('\n');
	fflush(stdout);
}

static int handle_command(char *line)
{
	char *argv[4] = {0};
	int argc = 0;
	for (char *tok = strtok(line, " \t\r\n"); tok && argc < 4; tok = strtok(NULL, " \t\r\n"))
		argv[argc++] = tok;
	if (argc == 0)
		return 0;

	if ((strcmp(argv[0], "press") == 0 || strcmp(argv[0], "release") == 0) && argc >= 3) {
		int i = button_index(argv[1], argv[2]);
		if (i < 0) {
			reply("ERR bad button %s %s", argv[1], argv[2]);
			return 0;
		}
		int press = argv[0][0] == 'p';
		double ms = argc == 4 ? atof(argv[3]) : 0;
		if (argc == 4 && ms <= 0) {
			reply("ERR bad duration %s", argv[3]);
			return 0;
		}
		cancel_actions(i);
		set_button(i, press);
		if (press && argc == 4)
			schedule(avr->cycle + ms_cycles(ms), i, 0);
		button_free_at[i] = avr->cycle + ms_cycles(press ? ms + 30 : 30);
		reply("OK %s %s %s at %.0f us", argv[0], argv[1], argv[2], sim_us());
	} else if (strcmp(argv[0], "tap") == 0 && argc >= 3) {
		int i = button_index(argv[1], argv[2]);
		double ms = argc == 4 ? atof(argv[3]) : 50;
		if (i < 0 || ms <= 0) {
			reply("ERR bad tap %s %s", argv[1], argc == 4 ? argv[3] : "");
			return 0;
		}
		uint64_t start = avr->cycle;
		if (start < last_tap_start + ms_cycles(5))
			start = last_tap_start + ms_cycles(5);
		if (start < button_free_at[i])
			start = button_free_at[i];
		if (schedule(start, i, 1) || schedule(start + ms_cycles(ms), i, 0)) {
			reply("ERR too many queued taps");
			return 0;
		}
		last_tap_start = start;
		button_free_at[i] = start + ms_cycles(ms + 30);
		reply("OK tap %s %s at %.0f us", argv[1], argv[2],
		      (double)start * 1e6 / (double)avr->frequency);
	} else if (strcmp(argv[0], "corrupt") == 0 && argc >= 3) {
		int rx = strcmp(argv[1], "rx") == 0;
		long nth = strtol(argv[2], NULL, 10);
		long mask = argc == 4 ? strtol(argv[3], NULL, 0) : 1;
		int *n = rx ? &n_corrupt_rx : &n_corrupt_tx;
		if ((!rx && strcmp(argv[1], "tx") != 0) || nth < 1 || mask < 1 || mask > 255 ||
		    *n == MAX_CORRUPT) {
			reply("ERR corrupt rx|tx NTH [MASK 1-255]");
			return 0;
		}
		__typeof__(corrupt_rx[0]) *list = rx ? corrupt_rx : corrupt_tx;
		list[*n].at = (rx ? rx_count : tx_count) + (uint64_t)nth - 1;
		list[*n].mask = (uint8_t)mask;
		(*n)++;
		reply("OK corrupt %s byte %llu", argv[1], (unsigned long long)list[*n - 1].at + 1);
	} else if (strcmp(argv[0], "mute") == 0) {
		muted = 1;
		reply("OK mute");
	} else if (strcmp(argv[0], "unmute") == 0) {
		drain_host_bytes();
		muted = 0;
		reply("OK unmute");
	} else if (strcmp(argv[0], "lose_acks") == 0 && argc == 2) {
		lose_acks = atoi(argv[1]);
		if (!lose_acks) { /* deliver what was being held */
			for (size_t k = 0; k < rx_line_len; k++)
				rx_deliver(rx_line[k]);
			rx_line_len = 0;
		}
		reply("OK lose_acks %d", lose_acks);
	} else if (strcmp(argv[0], "duplicate") == 0 && argc == 2) {
		duplicate_copies = atoi(argv[1]) < 1 ? 1 : atoi(argv[1]);
		reply("OK duplicate %d", duplicate_copies);
	} else if (strcmp(argv[0], "inject") == 0 && argc == 2) {
		size_t n = strlen(argv[1]);
		if (n % 2 || inject_len + n / 2 > sizeof(inject_buf)) {
			reply("ERR inject HEX (even length, at most %zu bytes queued)", sizeof(inject_buf));
			return 0;
		}
		for (size_t k = 0; k < n; k += 2) {
			int hi = hexval(argv[1][k]), lo = hexval(argv[1][k + 1]);
			if (hi < 0 || lo < 0) {
				reply("ERR inject: not hex");
				return 0;
			}
			inject_buf[inject_len++] = (uint8_t)(hi << 4 | lo);
		}
		if (tx_line_len == 0)
			flush_inject();
		reply("OK inject %zu bytes", n / 2);
	} else if (strcmp(argv[0], "leds?") == 0) {
		char bits[NLEDS + 1];
		for (int i = 0; i < NLEDS; i++)
			bits[i] = (latched >> i) & 1 ? '1' : '0';
		bits[NLEDS] = 0;
		reply("LEDS %s", bits);
	} else if (strcmp(argv[0], "lights?") == 0) {
		int n[NFIRES] = {0};
		for (int i = 0; i < NLEDS; i++)
			n[i / 3] += (latched >> i) & 1;
		reply("LIGHTS %d %d %d %d %d", n[0], n[1], n[2], n[3], n[4]);
	} else if (strcmp(argv[0], "time?") == 0) {
		reply("TIME %.0f %lu", sim_us(), latch_count);
	} else if (strcmp(argv[0], "millis") == 0 && argc == 2) {
		if (!have_millis) {
			reply("ERR no timer0_millis symbol in the ELF");
			return 0;
		}
		uint32_t v = (uint32_t)strtoul(argv[1], NULL, 0);
		/* not in the middle of the timer ISR's read-modify-write: wait for interrupts on */
		for (int k = 0; k < 100000 && !avr->sreg[S_I]; k++)
			avr_run(avr);
		for (int b = 0; b < 4; b++) /* little-endian, between two instructions: atomic */
			avr->data[millis_addr + b] = (uint8_t)(v >> (8 * b));
		reply("OK millis %lu at 0x%04x", (unsigned long)v, millis_addr);
	} else if (strcmp(argv[0], "reset") == 0 && (argc == 1 || strcmp(argv[1], "quiet") == 0)) {
		avr_reset(avr);
		reassert_buttons();
		tx_line_len = 0; /* a line cut by the reset is over */
		flush_inject();
		drop_tx_line = argc == 2;
		reply("OK reset%s", argc == 2 ? " quiet" : "");
	} else if (strcmp(argv[0], "quit") == 0) {
		return 1;
	} else {
		reply("ERR unknown command %s", argv[0]);
	}
	return 0;
}

/* Read whatever stdin has without blocking; run complete lines. Returns 1 to quit. */
static int poll_stdin(void)
{
	static char buf[4096];
	static size_t len;
	struct pollfd pfd = {.fd = STDIN_FILENO, .events = POLLIN};
	if (poll(&pfd, 1, 0) <= 0)
		return 0;
	ssize_t r = read(STDIN_FILENO, buf + len, sizeof(buf) - 1 - len);
	if (r <= 0)
		return 1; /* EOF: our parent has gone */
	len += (size_t)r;
	for (;;) {
		char *nl = memchr(buf, '\n', len);
		if (!nl)
			break;
		*nl = 0;
		if (handle_command(buf))
			return 1;
		size_t used = (size_t)(nl - buf) + 1;
		memmove(buf, nl + 1, len - used);
		len -= used;
	}
	if (len == sizeof(buf) - 1)
		len = 0; /* an absurd line: drop it */
	return 0;
}

/* ---- main ------------------------------------------------------------------------------- */

static uint64_t wall_ns(void)
{
	struct timespec ts;
	clock_gettime(CLOCK_MONOTONIC, &ts);
	return (uint64_t)ts.tv_sec * 1000000000ull + (uint64_t)ts.tv_nsec;
}

int main(int argc, char **argv)
{
	const char *mcu = "atmega328p";
	uint32_t freq = 16000000;
	int throttle = 1;
	const char *elf = NULL;
	for (int i = 1; i < argc; i++) {
		if (strcmp(argv[i], "--no-throttle") == 0)
			throttle = 0;
		else if (strcmp(argv[i], "--mcu") == 0 && i + 1 < argc)
			mcu = argv[++i];
		else if (strcmp(argv[i], "--freq") == 0 && i + 1 < argc)
			freq = (uint32_t)strtoul(argv[++i], NULL, 0);
		else if (argv[i][0] != '-' && !elf)
			elf = argv[i];
		else {
			fprintf(stderr, "usage: %s [--no-throttle] [--mcu NAME] [--freq HZ] firmware.elf\n",
				argv[0]);
			return 2;
		}
	}
	if (!elf) {
		fprintf(stderr, "usage: %s [--no-throttle] [--mcu NAME] [--freq HZ] firmware.elf\n", argv[0]);
		return 2;
	}

	/* libsimavr and uart_pty chat on stdout; keep stdout for our protocol until the PTY line. */
	fflush(stdout);
	int saved_stdout = dup(STDOUT_FILENO);
	dup2(STDERR_FILENO, STDOUT_FILENO);

	if (elf_read_firmware(elf, &firmware) != 0) {
		fprintf(stderr, "harness: cannot read %s\n", elf);
		return 1;
	}
	if (!firmware.mmcu[0])
		snprintf(firmware.mmcu, sizeof(firmware.mmcu), "%s", mcu);
	if (!firmware.frequency)
		firmware.frequency = freq;
	avr = avr_make_mcu_by_name(firmware.mmcu);
	if (!avr) {
		fprintf(stderr, "harness: unknown MCU %s\n", firmware.mmcu);
		return 1;
	}
	avr_init(avr);
	avr_load_firmware(avr, &firmware);
	find_millis();

	avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ(SR_PORT), SR_DATA_BIT),
				sr_data_cb, NULL);
	avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ(SR_PORT), SR_CLOCK_BIT),
				sr_clock_cb, NULL);
	avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ(SR_PORT), SR_LATCH_BIT),
				sr_latch_cb, NULL);
	for (int i = 0; i < NBUTTONS; i++) {
		button_irq[i] = avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ(button_pins[i].port),
					      button_pins[i].bit);
		set_button(i, 0);
	}

	uart_pty_init(avr, &uart);
	uart_pty_connect(&uart, '0');
	connect_filters();
	{ /* uart_pty_connect also made /tmp/simavr-uart0 point at our pty: a shared name that
	   * concurrent harnesses fight over. Drop it; the PTY line below is the way to find us. */
		char target[sizeof(uart.pty.slavename)] = {0};
		ssize_t n = readlink("/tmp/simavr-uart0", target, sizeof(target) - 1);
		if (n > 0 && strcmp(target, uart.pty.slavename) == 0)
			unlink("/tmp/simavr-uart0");
	}
	fflush(stdout);
	dup2(saved_stdout, STDOUT_FILENO);
	close(saved_stdout);
	if (!uart.pty.slavename[0]) {
		fprintf(stderr, "harness: no pty\n");
		return 1;
	}
	printf("PTY %s\n", uart.pty.slavename);
	fflush(stdout);

	const uint64_t check_every = firmware.frequency / 2000; /* cycles: 0.5 ms simulated */
	uint64_t next_check = avr->cycle + check_every;
	uint64_t wall0 = wall_ns();
	uint64_t cycle0 = avr->cycle;
	for (;;) {
		if (muted) { /* hung: time stands still for the firmware */
			struct timespec ts = {0, 500000};
			nanosleep(&ts, NULL);
			drain_host_bytes();
			if (poll_stdin())
				break;
			wall0 = wall_ns(); /* no sprint after unmute */
			cycle0 = avr->cycle;
			continue;
		}
		int state = avr_run(avr);
		if (state == cpu_Done || state == cpu_Crashed) {
			fprintf(stderr, "harness: firmware stopped (state %d)\n", state);
			break;
		}
		if (avr->cycle >= next_action)
			run_due_actions();
		if (avr->cycle < next_check)
			continue;
		next_check = avr->cycle + check_every;
		if (poll_stdin())
			break;
		if (!throttle)
			continue;
		uint64_t sim = (avr->cycle - cycle0) * 1000000000ull / firmware.frequency;
		uint64_t wall = wall_ns() - wall0;
		if (sim > wall + 1000000ull) { /* more than 1 ms ahead: wait for the clock */
			struct timespec ts = {.tv_sec = (time_t)((sim - wall) / 1000000000ull),
					      .tv_nsec = (long)((sim - wall) % 1000000000ull)};
			while (nanosleep(&ts, &ts) != 0 && errno == EINTR)
				;
		} else if (wall > sim + 50000000ull) { /* > 50 ms behind: fall behind, don't sprint */
			wall0 += wall - sim - 50000000ull;
		}
	}
	/* No uart_pty_stop(): it signals its thread with SIGINT; exiting closes the pty anyway. */
	fflush(stdout);
	return 0;
}
