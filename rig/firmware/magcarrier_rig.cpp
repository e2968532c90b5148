/* magcarrier rig firmware: Arduino Uno (ATmega328P, 16 MHz) driving four coils through two
 * L298N dual H-bridges, commanded over the framed serial protocol of rig/protocol/protocol.toml.
 *
 * Safety, whatever the host does:
 *   - coils are off at power-up until the first valid SET;
 *   - every duty is capped by max_duty (<= LIMIT_HARD_MAX_DUTY, the L298N's 2 A at the spec's
 *     supply voltage and coil resistance);
 *   - host-silence watchdog: no valid frame for watchdog_timeout_ms -> every coil off;
 *   - AVR hardware watchdog (LIMIT_HARDWARE_WATCHDOG_MS) resets the board if the loop hangs;
 *   - bad frames are counted and NAKed (best effort) but never change an output.
 * Between events the CPU sleeps in idle mode (timers, PWM and the UART keep running); Timer0's
 * millis() interrupt wakes it at least every 1.024 ms.
 */
#include <Arduino.h>
#include <avr/sleep.h>
#include <avr/wdt.h>

#include "frame.h"
#include "protocol.h"

static const uint8_t EN_PIN[LIMIT_CHANNELS] = PINS_ENABLE;
static const uint8_t IN_A_PIN[LIMIT_CHANNELS] = PINS_IN_A;
static const uint8_t IN_B_PIN[LIMIT_CHANNELS] = PINS_IN_B;

/* MCUSR as found at reset (read before anything clears it). */
static uint8_t reset_cause __attribute__((section(".noinit")));

extern "C" void early_init(void) __attribute__((naked, used, section(".init3")));
extern "C" void early_init(void) {
    reset_cause = MCUSR;
    MCUSR = 0;
    wdt_disable();
}

static uint16_t duty[LIMIT_CHANNELS];   /* applied duties, wire units */
static uint8_t reverse_mask;            /* bit k: coil k reversed */
static uint16_t watchdog_timeout_ms = LIMIT_WATCHDOG_TIMEOUT_MS_DEFAULT;
static uint16_t max_duty = LIMIT_HARD_MAX_DUTY;
static uint32_t bad_frames;
static uint16_t watchdog_trips;
static uint8_t last_seq;
static uint8_t flags;                   /* FLAG_WATCHDOG_TRIPPED | FLAG_ARMED (outputs_on computed) */
static uint32_t last_valid_ms;

static uint8_t chunk[PROTO_MAX_ENCODED];
static uint8_t chunk_len;
static bool chunk_overflow;
static uint8_t decoded[PROTO_MAX_ENCODED];
static uint8_t txbuf[FRAME_OUT_MAX];

static uint16_t get_u16(const uint8_t *p) { return (uint16_t)p[0] | ((uint16_t)p[1] << 8); }
static void put_u16(uint8_t *p, uint16_t v) { p[0] = (uint8_t)v; p[1] = (uint8_t)(v >> 8); }
static void put_u32(uint8_t *p, uint32_t v) {
    for (uint8_t i = 0; i < 4; i++) p[i] = (uint8_t)(v >> (8 * i));
}

static bool outputs_on(void) {
    for (uint8_t k = 0; k < LIMIT_CHANNELS; k++)
        if (duty[k]) return true;
    return false;
}

static void write_direction(uint8_t k) {
    bool rev = reverse_mask & (1U << k);
    digitalWrite(IN_A_PIN[k], rev ? LOW : HIGH);
    digitalWrite(IN_B_PIN[k], rev ? HIGH : LOW);
}

/* analogWrite() without its glitches: it connects the timer output before loading the new
 * compare value (the old duty shows for a few cycles) and, for 0 and 255, disconnects the timer
 * before setting the port (a short spike to the other level). Here the level or compare value
 * is set first, then the output is switched over. */
static void pwm_write(uint8_t pin, uint8_t v) {
    volatile uint8_t *tccr, *ocr;
    uint8_t com;
    switch (digitalPinToTimer(pin)) {
    case TIMER1A: tccr = &TCCR1A; ocr = (volatile uint8_t *)&OCR1AL; com = _BV(COM1A1); break;
    case TIMER1B: tccr = &TCCR1A; ocr = (volatile uint8_t *)&OCR1BL; com = _BV(COM1B1); break;
    case TIMER2A: tccr = &TCCR2A; ocr = &OCR2A; com = _BV(COM2A1); break;
    case TIMER2B: tccr = &TCCR2A; ocr = &OCR2B; com = _BV(COM2B1); break;
    default: analogWrite(pin, v); return; /* not a Timer1/Timer2 pin: Arduino's way */
    }
    volatile uint8_t *port = portOutputRegister(digitalPinToPort(pin));
    uint8_t mask = digitalPinToBitMask(pin);
    if (v == 0 || v == 255) {
        if (v) *port |= mask; else *port &= (uint8_t)~mask;
        *tccr &= (uint8_t)~com;
    } else {
        *ocr = v;
        *tccr |= com;
    }
}

static void apply_channel(uint8_t k) {
    pwm_write(EN_PIN[k], frame_pwm_count(duty[k]));
}

static void all_off(void) {
    for (uint8_t k = 0; k < LIMIT_CHANNELS; k++) {
        duty[k] = 0;
        apply_channel(k);
    }
}

static void send(uint8_t type, uint8_t seq, const uint8_t *payload, uint8_t len, bool best_effort) {
    uint8_t n = frame_encode(type, seq, payload, len, txbuf);
    if (best_effort && Serial.availableForWrite() < n) return; /* never block on garbage */
    Serial.write(txbuf, n);
}

static void ack(uint8_t type, uint8_t seq) { send(MSG_ACK, seq, &type, 1, false); }

static void nak(uint8_t type, uint8_t seq, uint8_t err, bool best_effort) {
    uint8_t p[MSG_NAK_LEN];
    p[MSG_NAK_OFF_COMMAND] = type;
    p[MSG_NAK_OFF_ERROR] = err;
    send(MSG_NAK, seq, p, MSG_NAK_LEN, best_effort);
}

static void send_status(uint8_t seq) {
    uint8_t p[MSG_STATUS_REPLY_LEN];
    p[MSG_STATUS_REPLY_OFF_VERSION_MAJOR] = PROTO_VERSION_MAJOR;
    p[MSG_STATUS_REPLY_OFF_VERSION_MINOR] = PROTO_VERSION_MINOR;
    put_u32(p + MSG_STATUS_REPLY_OFF_UPTIME_MS, millis());
    p[MSG_STATUS_REPLY_OFF_LAST_SEQ] = last_seq;
    put_u32(p + MSG_STATUS_REPLY_OFF_BAD_FRAMES, bad_frames);
    put_u16(p + MSG_STATUS_REPLY_OFF_WATCHDOG_TRIPS, watchdog_trips);
    for (uint8_t k = 0; k < LIMIT_CHANNELS; k++)
        put_u16(p + MSG_STATUS_REPLY_OFF_DUTY + 2 * k, duty[k]);
    p[MSG_STATUS_REPLY_OFF_REVERSE_MASK] = reverse_mask;
    p[MSG_STATUS_REPLY_OFF_FLAGS] = flags | (outputs_on() ? FLAG_OUTPUTS_ON : 0);
    put_u16(p + MSG_STATUS_REPLY_OFF_WATCHDOG_TIMEOUT_MS, watchdog_timeout_ms);
    put_u16(p + MSG_STATUS_REPLY_OFF_MAX_DUTY, max_duty);
    p[MSG_STATUS_REPLY_OFF_RESET_CAUSE] = reset_cause;
    send(MSG_STATUS_REPLY, seq, p, MSG_STATUS_REPLY_LEN, false);
}

static void handle(const frame_t *f) {
    switch (f->type) {
    case MSG_PING:
        ack(f->type, f->seq);
        break;
    case MSG_SET:
        for (uint8_t k = 0; k < LIMIT_CHANNELS; k++) {
            uint16_t d = get_u16(f->payload + MSG_SET_OFF_DUTY + 2 * k);
            duty[k] = d > max_duty ? max_duty : d;
            apply_channel(k);
        }
        flags = (uint8_t)((flags | FLAG_ARMED) & ~FLAG_WATCHDOG_TRIPPED);
        ack(f->type, f->seq);
        break;
    case MSG_STOP:
        all_off();
        ack(f->type, f->seq);
        break;
    case MSG_STATUS:
        send_status(f->seq);
        break;
    case MSG_CONFIG: {
        uint16_t t = get_u16(f->payload + MSG_CONFIG_OFF_WATCHDOG_TIMEOUT_MS);
        uint16_t m = get_u16(f->payload + MSG_CONFIG_OFF_MAX_DUTY);
        if (t < LIMIT_WATCHDOG_TIMEOUT_MS_MIN || t > LIMIT_WATCHDOG_TIMEOUT_MS_MAX ||
            m > LIMIT_HARD_MAX_DUTY) {
            nak(f->type, f->seq, ERR_RANGE, false);
            break;
        }
        watchdog_timeout_ms = t;
        max_duty = m;
        for (uint8_t k = 0; k < LIMIT_CHANNELS; k++)
            if (duty[k] > max_duty) {
                duty[k] = max_duty;
                apply_channel(k);
            }
        ack(f->type, f->seq);
        break;
    }
    case MSG_SET_DIRECTIONS: {
        uint8_t mask = f->payload[MSG_SET_DIRECTIONS_OFF_REVERSE_MASK];
        if (mask & (uint8_t)~((1U << LIMIT_CHANNELS) - 1U)) {
            nak(f->type, f->seq, ERR_RANGE, false);
            break;
        }
        for (uint8_t k = 0; k < LIMIT_CHANNELS; k++) {
            if (((mask ^ reverse_mask) >> k) & 1U) {
                pwm_write(EN_PIN[k], 0); /* bridge disabled while its inputs swap */
                reverse_mask ^= (uint8_t)(1U << k);
                write_direction(k);
                apply_channel(k);
            }
        }
        ack(f->type, f->seq);
        break;
    }
    }
}

static void end_of_chunk(void) {
    if (chunk_overflow) {
        bad_frames++;
        nak(0, 0, ERR_FRAMING, true);
        return;
    }
    if (chunk_len == 0) return; /* empty chunk (repeated delimiter): ignored */
    frame_t f;
    uint8_t err = frame_parse(chunk, chunk_len, decoded, &f);
    if (err) {
        bad_frames++;
        nak(f.type, f.seq, err, true);
        return;
    }
    last_valid_ms = millis();
    last_seq = f.seq;
    handle(&f);
}

static void on_byte(uint8_t b) {
    if (b == 0) {
        end_of_chunk();
        chunk_len = 0;
        chunk_overflow = false;
    } else if (chunk_len < PROTO_MAX_ENCODED) {
        chunk[chunk_len++] = b;
    } else {
        chunk_overflow = true;
    }
}

static void host_watchdog(void) {
    if (outputs_on() && (uint32_t)(millis() - last_valid_ms) >= watchdog_timeout_ms) {
        all_off();
        watchdog_trips++;
        flags |= FLAG_WATCHDOG_TRIPPED;
    }
}

void setup(void) {
    for (uint8_t k = 0; k < LIMIT_CHANNELS; k++) {
        digitalWrite(EN_PIN[k], LOW);
        pinMode(EN_PIN[k], OUTPUT);
        pinMode(IN_A_PIN[k], OUTPUT);
        pinMode(IN_B_PIN[k], OUTPUT);
        write_direction(k);
    }
#if LIMIT_HARDWARE_WATCHDOG_MS == 60
    wdt_enable(WDTO_60MS);
#elif LIMIT_HARDWARE_WATCHDOG_MS == 120
    wdt_enable(WDTO_120MS);
#elif LIMIT_HARDWARE_WATCHDOG_MS == 250
    wdt_enable(WDTO_250MS);
#elif LIMIT_HARDWARE_WATCHDOG_MS == 500
    wdt_enable(WDTO_500MS);
#else
#error "hardware_watchdog_ms must be 60, 120, 250 or 500"
#endif
    Serial.begin(PROTO_BAUD);
    uint8_t p[MSG_BOOT_LEN];
    p[MSG_BOOT_OFF_VERSION_MAJOR] = PROTO_VERSION_MAJOR;
    p[MSG_BOOT_OFF_VERSION_MINOR] = PROTO_VERSION_MINOR;
    p[MSG_BOOT_OFF_RESET_CAUSE] = reset_cause;
    Serial.write((uint8_t)0); /* delimiter: ends any garbage the host side still holds */
    send(MSG_BOOT, 0, p, MSG_BOOT_LEN, false);
    last_valid_ms = millis();
}

void loop(void) {
    wdt_reset();
    for (uint8_t budget = 64; budget && Serial.available() > 0; budget--)
        on_byte((uint8_t)Serial.read());
    host_watchdog();
    set_sleep_mode(SLEEP_MODE_IDLE);
    cli();
    if (Serial.available() == 0) {
        sleep_enable();
        sei();
        sleep_cpu();
        sleep_disable();
    }
    sei();
}
