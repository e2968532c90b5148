/* magcarrier-simavr: runs the rig firmware on a simulated ATmega328P (simavr), bridges its UART0
 * to a pseudo-terminal and reports the coil driver outputs with simulated timestamps.
 *
 * The pty bridge follows simavr's uart_pty part (openpty, raw mode, the UART's XON/XOFF IRQs of
 * avr_uart.h) but runs in the simulation thread instead of uart_pty's own thread: in simavr 1.6
 * that thread stops forever once its 512-byte FIFO fills while no byte goes out (its select()
 * then has no fd and `continue`s before moving the bytes it already read), it adds up to 0.5 ms
 * of latency per direction (select timeout), and it shares its FIFOs with the simulation thread
 * without locks. One thread, non-blocking fds, no such races.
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
 *   @HANG <t_ns>                   SIGUSR1 received: the CPU now spins in place (watchdog test)
 *   @EXIT <t_ns> <state> tx_dropped=<n>
 *                                  the simulation ended (state: done, crashed, signal), with the
 *                                  count of firmware bytes dropped because the host did not read
 * t_ns is simulated time (cycles / 16 MHz) in nanoseconds.
 *
 * Pacing: every 100 simulated microseconds the harness compares simulated time with
 * clock_gettime(CLOCK_MONOTONIC) and sleeps while it is ahead (in ppoll on the pty: bytes the
 * host writes meanwhile wake it and go into the UART at once, not at the next 100 us input
 * pump); when it falls more than 2 ms
 * behind it does not catch up (simulated time would run faster than the host's clock), it
 * slips. simavr's own sleep callback
 * (usleep on AVR sleep) is replaced so the two do not add up.
 */
#define _GNU_SOURCE
#include <errno.h>
#include <fcntl.h>
#include <poll.h>
#include <signal.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/prctl.h>
#include <sys/syscall.h>
#include <time.h>
#include <unistd.h>

#include <avr_extint.h>
#include <avr_ioport.h>
#include <avr_uart.h>
#include <sim_avr.h>
#include <sim_elf.h>
#include <sim_time.h>
#include <pty.h>
#include <termios.h>

#include "protocol.h"


#define MCU "atmega328p"
#define FREQUENCY 16000000UL
#define PACE_CYCLES 1600         /* 100 us */
#define FLUSH_CYCLES 1600        /* move host bytes into the UART every 100 us (and at once when
                                    * a pacing sleep is woken by the host) */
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
static int pty_master = -1, pty_slave = -1;
static char pty_name[128];
static int xon;                          /* the UART accepts bytes (XON seen, no XOFF since) */
static avr_irq_t *uart_in;               /* UART_IRQ_INPUT: bytes into the simulated UART */
static uint8_t rxq[512];                 /* bytes read from the pty, not yet in the UART */
static size_t rxq_len, rxq_pos;
static volatile sig_atomic_t stop_signal;
static pin_t en_pin[LIMIT_CHANNELS], in_a[LIMIT_CHANNELS], in_b[LIMIT_CHANNELS];
static pwm_t en_pwm[LIMIT_CHANNELS];
static uint8_t last_out[LIMIT_CHANNELS + 1];
static int have_last;
static avr_flashaddr_t last_pc;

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

/* Bytes from the firmware go to the (non-blocking) pty master, one frame per write (at its
 * delimiter), so the host wakes once per reply instead of reading it piecewise; what a full pty
 * did not take is retried at the next pacing step. If the host does not read and the pty stays
 * full, bytes are dropped, like on a real UART with nobody listening. */
static uint8_t txq[4096];
static size_t txq_len;
static int txq_frame;                    /* txq holds a complete frame (a delimiter) */
static unsigned long long tx_dropped;

static void flush_tx(void) {
    if (!txq_len) return;
    ssize_t w = write(pty_master, txq, txq_len);
    if (w <= 0) return;
    memmove(txq, txq + w, txq_len - (size_t)w);
    txq_len -= (size_t)w;
    if (!txq_len) txq_frame = 0;
}

static void on_uart_output(struct avr_irq_t *irq, uint32_t value, void *param) {
    (void)irq; (void)param;
    if (txq_len < sizeof txq) txq[txq_len++] = (uint8_t)value;
    else tx_dropped++;
    if ((value & 0xFF) == 0) {
        printf("@TX %llu\n", (unsigned long long)sim_ns());
        txq_frame = 1;
        flush_tx();
    }
}

/* simavr 1.6's UART only signals XON (room again after an XOFF) when the firmware reads UCSR0A
 * while its receive FIFO is empty; Arduino's RX interrupt reads UCSR0A *before* UDR0, so after
 * the last buffered byte nobody may read it again. Reading the register through the UART's own
 * handler has no side effect on the firmware (a status read clears no flag) and raises XON once
 * the FIFO has drained. */
enum { UCSR0A_ = 0xC0 };

static void on_xon(struct avr_irq_t *irq, uint32_t value, void *param) {
    (void)irq; (void)value; (void)param;
    xon = 1;
}

static void on_xoff(struct avr_irq_t *irq, uint32_t value, void *param) {
    (void)irq; (void)value; (void)param;
    xon = 0;
}

/* Host -> UART, every FLUSH_CYCLES: read what the host wrote, feed the UART while it has room. */
static avr_cycle_count_t pump_input(avr_t *a, avr_cycle_count_t when, void *param) {
    (void)param;
    if (rxq_pos == rxq_len) {
        ssize_t n = read(pty_master, rxq, sizeof rxq);
        rxq_pos = 0;
        rxq_len = n > 0 ? (size_t)n : 0;
    }
    if (rxq_pos < rxq_len && !xon) {
        int io = AVR_DATA_TO_IO(UCSR0A_);
        if (a->io[io].r.c) a->io[io].r.c(a, UCSR0A_, a->io[io].r.param);
    }
    while (xon && rxq_pos < rxq_len) /* an XOFF raised inside avr_raise_irq ends the loop */
        avr_raise_irq(uart_in, rxq[rxq_pos++]);
    return when + FLUSH_CYCLES;
}

static int open_pty(void) {
    if (openpty(&pty_master, &pty_slave, pty_name, NULL, NULL) < 0) return -1;
    struct termios tio;
    for (int i = 0; i < 2; i++) {
        int fd = i ? pty_slave : pty_master;
        tcgetattr(fd, &tio);
        cfmakeraw(&tio);
        tcsetattr(fd, TCSANOW, &tio);
    }
    /* The slave stays open here: the master never sees a hang-up (EIO) when the host closes
     * and reopens the port. The master is non-blocking: a full pty never stalls the simulation
     * (the host may be blocked writing while the simulation would wait for it to read). */
    return fcntl(pty_master, F_SETFL, fcntl(pty_master, F_GETFL) | O_NONBLOCK);
}

static void no_sleep(avr_t *a, avr_cycle_count_t how_long) { (void)a; (void)how_long; }

static void on_signal(int sig) { stop_signal = sig; }

/* SIGUSR1: simulate a firmware hang (tests of the AVR hardware watchdog): the CPU is sent to a
 * `rjmp .` placed in the last flash word; interrupts still run, the main loop never again. */
static volatile sig_atomic_t hang_request;
static void on_hang(int sig) { (void)sig; hang_request = 1; }

static void hang_now(void) {
    uint32_t at = (avr->flashend + 1) - 2;
    avr->flash[at] = 0xFF; /* rjmp .-2 (0xCFFF), little-endian */
    avr->flash[at + 1] = 0xCF;
    avr->pc = at;
    printf("@HANG %llu\n", (unsigned long long)sim_ns());
}

/* Ask the scheduler (Linux >= 6.12, EEVDF) for a short time slice: the harness runs briefly and
 * often (a fraction of a core), so an earlier virtual deadline lets it preempt CPU-bound tasks
 * when it wakes instead of waiting out their slice (several ms) on a loaded machine. A fairness
 * hint, not a priority: its share of the CPU stays the same. Older kernels refuse it (ignored). */
struct sched_attr_v1 {
    uint32_t size, sched_policy;
    uint64_t sched_flags;
    int32_t sched_nice;
    uint32_t sched_priority;
    uint64_t sched_runtime, sched_deadline, sched_period;
};

static void request_short_slice(void) {
    struct sched_attr_v1 attr = {.size = sizeof attr, .sched_policy = 0 /* SCHED_OTHER */,
                                 .sched_runtime = 100000 /* ns */};
    if (syscall(SYS_sched_setattr, 0, &attr, 0) != 0 && getenv("MAGCARRIER_SIMAVR_DEBUG"))
        perror("sched_setattr");
}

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
    prctl(PR_SET_TIMERSLACK, 1000UL); /* 1 us: pacing sleeps are short */
    request_short_slice();
    signal(SIGTERM, on_signal);
    signal(SIGINT, on_signal);
    signal(SIGUSR1, on_hang);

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

    if (open_pty() < 0) {
        perror("openpty");
        return 2;
    }
    uint32_t uart_flags = 0; /* binary data: no stdio echo; no usleep() on status polling */
    avr_ioctl(avr, AVR_IOCTL_UART_GET_FLAGS('0'), &uart_flags);
    uart_flags &= ~(uint32_t)(AVR_UART_FLAG_STDIO | AVR_UART_FLAG_POLL_SLEEP);
    avr_ioctl(avr, AVR_IOCTL_UART_SET_FLAGS('0'), &uart_flags);
    uart_in = avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_INPUT);
    avr_irq_t *uart_out = avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUTPUT);
    avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUT_XON),
                            on_xon, NULL);
    avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUT_XOFF),
                            on_xoff, NULL);
    avr_irq_register_notify(uart_in, on_uart_input, NULL);
    avr_irq_register_notify(uart_out, on_uart_output, NULL);
    avr_cycle_timer_register(avr, FLUSH_CYCLES, pump_input, NULL);
    printf("@PTY %s\n", pty_name);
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
        if (avr->pc == 0 && last_pc != 0) { /* the firmware never jumps to the reset vector */
            printf("@RESET %llu\n", (unsigned long long)sim_ns());
            /* avr_reset() dropped every cycle timer, ours included */
            avr_cycle_timer_cancel(avr, pump_input, NULL);
            avr_cycle_timer_register(avr, FLUSH_CYCLES, pump_input, NULL);
        }
        last_pc = avr->pc;
        if (hang_request) {
            hang_request = 0;
            hang_now();
        }
        check_outputs();
        if (avr->cycle >= next_pace) {
            next_pace = avr->cycle + PACE_CYCLES;
            if (txq_frame || txq_len > sizeof txq / 2) flush_tx(); /* rest of a frame, or no delimiter */
            if (speed > 0) {
                double ahead = (double)sim_ns() / speed - (double)(now_ns() - wall0 - slip);
                if (ahead > 200000.0) {
                    /* Sleep until wall-clock catches up, but wake at once when the host writes
                     * (the simulation then runs at most this far ahead of real time). */
                    struct timespec ts = {(time_t)(ahead / 1e9), (long)((uint64_t)ahead % 1000000000ULL)};
                    struct pollfd pfd = {.fd = pty_master, .events = POLLIN};
                    int nfds = rxq_pos == rxq_len ? 1 : 0;
                    if (ppoll(&pfd, nfds, &ts, NULL) > 0 && (pfd.revents & POLLIN))
                        pump_input(avr, avr->cycle, NULL); /* host bytes into the UART now */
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
    printf("@EXIT %llu %s tx_dropped=%llu\n", (unsigned long long)sim_ns(), why, tx_dropped);
    fflush(stdout);
    return 0;
}
