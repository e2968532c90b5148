/* magcarrier-simavr: runs the rig firmware on a simulated ATmega328P (simavr), bridges its UART0
 * to a pseudo-terminal with simavr's uart_pty part and reports the coil driver outputs with
 * simulated timestamps.
 *
 * Usage: magcarrier-simavr [--speed S] [--heartbeat-ms N] firmware.elf
 *   --speed S        pace the simulation at S x wall-clock time (default 1 = real time; 0 = as
 *                    fast as possible).
 *   --heartbeat-ms N print a time line every N simulated ms (default 10; 0 = never).
 *
 * Output on stdout, one event per line (lines from simavr itself do not start with '@'):
 *   @PTY <path>                    pseudo-terminal to open (pyserial), printed once at start
 *   @READY <mcu> <hz>              the simulation starts
 *   @PINS <t_ns> <e0> <e1> <e2> <e3> <in>
 *                                  whenever an output changes: e_k = effective PWM count (0..255)
 *                                  on coil k's enable pin, in = IN pin bits (bit 2k = in_a of coil
 *                                  k, bit 2k+1 = in_b), as hex
 *   @RX <t_ns>                     a frame delimiter (0x00) entered the UART from the host
 *   @TX <t_ns>                     the firmware sent a frame delimiter
 *   @T <t_ns> <wall_ns> <slip_ns>  heartbeat: simulated and wall-clock time since start, and the
 *                                  wall-clock time the simulation fell behind (CPU starvation)
 *   @RESET <t_ns>                  the MCU reset (e.g. the AVR hardware watchdog fired)
 *   @EXIT <t_ns> <state>           the simulation ended (state: done, crashed, signal)
 * t_ns is simulated time (cycles / 16 MHz) in nanoseconds.
 *
 * Pacing: every 100 simulated microseconds the harness compares simulated time with
 * clock_gettime(CLOCK_MONOTONIC) and sleeps while it is ahead; when it falls more than 2 ms
 * behind it does not catch up (simulated time would run faster than the host's clock), it
 * slips. simavr's own sleep callback
 * (usleep on AVR sleep) is replaced so the two do not add up.
 */
#define _GNU_SOURCE
#include <errno.h>
#include <signal.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/prctl.h>
#include <time.h>
#include <unistd.h>

#include <avr_extint.h>
#include <avr_ioport.h>
#include <avr_uart.h>
#include <sim_avr.h>
#include <sim_elf.h>
#include <sim_time.h>
#include <uart_pty.h>

#include "protocol.h"

/* Exported by simavr's uart_pty.c (1.6) but not declared in its header. */
avr_cycle_count_t uart_pty_flush_timer(avr_t *avr, avr_cycle_count_t when, void *param);

#define MCU "atmega328p"
#define FREQUENCY 16000000UL
#define PACE_CYCLES 1600         /* 100 us */
#define FLUSH_CYCLES 800         /* move host bytes into the UART every 50 us */
#define MAX_LAG_NS 2000000ULL    /* behind wall-clock by more than this: slip, do not catch up */

/* ATmega328P data-space addresses. */
enum { DDRB_ = 0x24, PORTB_ = 0x25, DDRC_ = 0x27, PORTC_ = 0x28, DDRD_ = 0x2A, PORTD_ = 0x2B,
       TCCR0A_ = 0x44, OCR0A_ = 0x47, OCR0B_ = 0x48, TCCR1A_ = 0x80, OCR1AL_ = 0x88,
       OCR1BL_ = 0x8A, TCCR2A_ = 0xB0, OCR2A_ = 0xB3, OCR2B_ = 0xB4 };

typedef struct { uint8_t port, ddr, bit; } pin_t;
typedef struct { uint8_t tccr, com_bit, ocr; } pwm_t;

/* Arduino Uno pin number -> port register, DDR register, bit. */
static pin_t uno_pin(int n) {
    if (n < 8) return (pin_t){PORTD_, DDRD_, (uint8_t)n};
    if (n < 14) return (pin_t){PORTB_, DDRB_, (uint8_t)(n - 8)};
    return (pin_t){PORTC_, DDRC_, (uint8_t)(n - 14)};
}

/* Arduino Uno PWM pin -> timer output compare (COMxA1 is bit 7, COMxB1 bit 5). */
static pwm_t uno_pwm(int n) {
    switch (n) {
    case 3: return (pwm_t){TCCR2A_, 5, OCR2B_};
    case 5: return (pwm_t){TCCR0A_, 5, OCR0B_};
    case 6: return (pwm_t){TCCR0A_, 7, OCR0A_};
    case 9: return (pwm_t){TCCR1A_, 7, OCR1AL_};
    case 10: return (pwm_t){TCCR1A_, 5, OCR1BL_};
    case 11: return (pwm_t){TCCR2A_, 7, OCR2A_};
    default: fprintf(stderr, "pin %d is not a PWM pin\n", n); exit(2);
    }
}

static avr_t *avr;
static uart_pty_t pty;
static volatile sig_atomic_t stop_signal;
static pin_t en_pin[LIMIT_CHANNELS], in_a[LIMIT_CHANNELS], in_b[LIMIT_CHANNELS];
static pwm_t en_pwm[LIMIT_CHANNELS];
static uint8_t last_out[LIMIT_CHANNELS + 1];
static int have_last;
static avr_cycle_count_t last_cycle_seen;

static uint64_t now_ns(void) {
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (uint64_t)ts.tv_sec * 1000000000ULL + (uint64_t)ts.tv_nsec;
}

static uint64_t sim_ns(void) { return avr_cycles_to_nsec(avr, avr->cycle); }

static int bit(uint8_t addr, uint8_t b) { return (avr->data[addr] >> b) & 1; }

static void sample_outputs(uint8_t *out) {
    uint8_t in = 0;
    for (int k = 0; k < LIMIT_CHANNELS; k++) {
        uint8_t e = 0;
        if (bit(en_pin[k].ddr, en_pin[k].bit)) {
            if (bit(en_pwm[k].tccr, en_pwm[k].com_bit))
                e = avr->data[en_pwm[k].ocr];
            else
                e = bit(en_pin[k].port, en_pin[k].bit) ? 255 : 0;
        }
        out[k] = e;
        if (bit(in_a[k].ddr, in_a[k].bit) && bit(in_a[k].port, in_a[k].bit)) in |= 1U << (2 * k);
        if (bit(in_b[k].ddr, in_b[k].bit) && bit(in_b[k].port, in_b[k].bit)) in |= 1U << (2 * k + 1);
    }
    out[LIMIT_CHANNELS] = in;
}

static void check_outputs(void) {
    uint8_t out[LIMIT_CHANNELS + 1];
    sample_outputs(out);
    if (have_last && memcmp(out, last_out, sizeof out) == 0) return;
    memcpy(last_out, out, sizeof out);
    have_last = 1;
    printf("@PINS %llu", (unsigned long long)sim_ns());
    for (int k = 0; k < LIMIT_CHANNELS; k++) printf(" %u", out[k]);
    printf(" %02x\n", out[LIMIT_CHANNELS]);
}

static void on_uart_input(struct avr_irq_t *irq, uint32_t value, void *param) {
    (void)irq; (void)param;
    if ((value & 0xFF) == 0) printf("@RX %llu\n", (unsigned long long)sim_ns());
}

static void on_uart_output(struct avr_irq_t *irq, uint32_t value, void *param) {
    (void)irq; (void)param;
    if ((value & 0xFF) == 0) printf("@TX %llu\n", (unsigned long long)sim_ns());
}

static avr_cycle_count_t flush_host_bytes(avr_t *a, avr_cycle_count_t when, void *param) {
    uart_pty_flush_timer(a, when, param);
    return when + FLUSH_CYCLES;
}

static void no_sleep(avr_t *a, avr_cycle_count_t how_long) { (void)a; (void)how_long; }

static void on_signal(int sig) { stop_signal = sig; }

static void usage(const char *argv0) {
    fprintf(stderr, "usage: %s [--speed S] [--heartbeat-ms N] firmware.elf\n", argv0);
    exit(2);
}

int main(int argc, char **argv) {
    double speed = 1.0;
    long heartbeat_ms = 10;
    const char *elf = NULL;
    for (int i = 1; i < argc; i++) {
        if (!strcmp(argv[i], "--speed") && i + 1 < argc) speed = atof(argv[++i]);
        else if (!strcmp(argv[i], "--heartbeat-ms") && i + 1 < argc) heartbeat_ms = atol(argv[++i]);
        else if (argv[i][0] == '-') usage(argv[0]);
        else elf = argv[i];
    }
    if (!elf || speed < 0) usage(argv[0]);
    setvbuf(stdout, NULL, _IOLBF, 0);
    prctl(PR_SET_PDEATHSIG, SIGTERM);
    signal(SIGTERM, on_signal);
    signal(SIGINT, on_signal);

    static union { elf_firmware_t fw; char pad[1 << 16]; } f; /* pad: layout-size safety */
    memset(&f, 0, sizeof f);
    if (elf_read_firmware(elf, &f.fw) != 0) {
        fprintf(stderr, "cannot read firmware %s\n", elf);
        return 2;
    }
    strcpy(f.fw.mmcu, MCU);
    f.fw.frequency = FREQUENCY;
    avr = avr_make_mcu_by_name(f.fw.mmcu);
    if (!avr) {
        fprintf(stderr, "unknown MCU %s\n", f.fw.mmcu);
        return 2;
    }
    avr_init(avr);
    avr_load_firmware(avr, &f.fw);
    avr->frequency = FREQUENCY;
    avr->sleep = no_sleep;
    /* simavr polls a low-level INT0/INT1 pin every cycle ("strict" level trigger) even with the
     * interrupt disabled; D2/D3 are coil pins here and the firmware uses no external
     * interrupt, so turn the polling off (it made the simulation ~100x slower when idle). */
    avr_extint_set_strict_lvl_trig(avr, 0, 0);
    avr_extint_set_strict_lvl_trig(avr, 1, 0);

    const int en[LIMIT_CHANNELS] = PINS_ENABLE, ia[LIMIT_CHANNELS] = PINS_IN_A,
              ib[LIMIT_CHANNELS] = PINS_IN_B;
    for (int k = 0; k < LIMIT_CHANNELS; k++) {
        en_pin[k] = uno_pin(en[k]);
        en_pwm[k] = uno_pwm(en[k]);
        in_a[k] = uno_pin(ia[k]);
        in_b[k] = uno_pin(ib[k]);
    }

    uart_pty_init(avr, &pty);
    uart_pty_connect(&pty, '0');
    avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_INPUT),
                            on_uart_input, NULL);
    avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUTPUT),
                            on_uart_output, NULL);
    avr_cycle_timer_register(avr, FLUSH_CYCLES, flush_host_bytes, &pty);
    printf("@PTY %s\n", pty.pty.slavename);
    printf("@READY %s %lu\n", MCU, FREQUENCY);

    const uint64_t wall0 = now_ns();
    uint64_t slip = 0; /* wall-clock time the simulation fell behind and did not make up */
    const avr_cycle_count_t hb_cycles = (avr_cycle_count_t)heartbeat_ms * (FREQUENCY / 1000);
    avr_cycle_count_t next_pace = 0, next_hb = hb_cycles;
    const char *why = "signal";
    while (!stop_signal) {
        int state = avr_run(avr);
        if (state == cpu_Done || state == cpu_Crashed) {
            why = state == cpu_Done ? "done" : "crashed";
            break;
        }
        if (avr->cycle < last_cycle_seen) { /* reset rewinds nothing, but be safe */
            printf("@RESET %llu\n", (unsigned long long)sim_ns());
        }
        last_cycle_seen = avr->cycle;
        check_outputs();
        if (avr->cycle >= next_pace) {
            next_pace = avr->cycle + PACE_CYCLES;
            if (speed > 0) {
                double ahead = (double)sim_ns() / speed - (double)(now_ns() - wall0 - slip);
                if (ahead > 200000.0) {
                    struct timespec ts = {(time_t)(ahead / 1e9), (long)((uint64_t)ahead % 1000000000ULL)};
                    nanosleep(&ts, NULL);
                } else if (ahead < -(double)MAX_LAG_NS) {
                    /* Starved of CPU: never catch up by running faster than real time (that
                     * would stretch the host's wall-clock gaps in simulated time); slip. */
                    slip += (uint64_t)(-ahead);
                }
            }
            if (hb_cycles && avr->cycle >= next_hb) {
                next_hb += hb_cycles;
                printf("@T %llu %llu %llu\n", (unsigned long long)sim_ns(),
                       (unsigned long long)(now_ns() - wall0), (unsigned long long)slip);
            }
        }
    }
    printf("@EXIT %llu %s\n", (unsigned long long)sim_ns(), why);
    fflush(stdout);
    _exit(0); /* uart_pty's thread blocks in select; no orderly join needed */
}
