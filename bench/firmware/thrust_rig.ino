// Reference firmware of the thrust rig: the board side of docs/bench_protocol.md.
//
// Board: an Arduino Mega 2560 (8 analog inputs for 4 motors x 2 FSR-402 pucks) or any
// Arduino-class board with enough analog pins (an Uno's ATmega328P in TQFP has A6/A7).
// Each FSR is in a voltage divider: FSR from +5 V to the analog pin, R_M from the pin to
// ground, so Vout = Vcc * R_M / (R_M + R_FSR). ESCs on ESC_PINS, driven by the Timer1 servo
// driver below. Optional channels are compiled in with the HAVE_* macros.
// Build: bench/firmware/Makefile (Debian's gcc-avr and arduino-core-avr, no IDE needed).
//
// The same behaviour is implemented in Python by bench/board.py (the virtual rig); keep
// them in step. Protocol version 1.
//
// Safety: the motors are at the minimum PWM at boot; PWM above it needs ARM; only one motor
// runs at a time; no valid host line for 500 ms while armed -> all motors to minimum,
// disarmed, "WDT" sent, and PWM refused until an explicit ARM (latched). On boards with
// native USB (Leonardo, Micro, Due native port) a closed port (DTR drop) stops at once.

#include <avr/sleep.h>

#define PROTOCOL_VERSION 1
#define FIRMWARE "thrust-rig-ino"
#define MOTORS 4
#define SENSORS_PER_MOTOR 2
#define R_M_OHM 10000L
#define ADC_MAX 1023
#define PWM_MIN_US 1000
#define PWM_MAX_US 2000
#define WATCHDOG_MS 500UL
#define READY_REPEAT_MS 1000UL
#define LINE_MAX 160
#define BAUD 115200UL
#define PWM_FIELD_MIN 800
#define PWM_FIELD_MAX 2200
#define MOTOR_FIELD_MAX 16
#define STREAM_FIELD_MAX_MS 60000
#define LOAD_FIELD_MAX_G 100000.0
#define LONG_FIELD_MAX 2147483647L
#define SENSORS (MOTORS * SENSORS_PER_MOTOR)
#define UART_BITS_PER_BYTE 10UL  // 8N1: start, 8 data, stop

// #define HAVE_RPM      // optical tachometer on an interrupt pin
// #define HAVE_VOLTAGE  // battery divider on A8
// #define HAVE_CURRENT  // current sensor on A9
// #define HAVE_TORQUE   // HX711 torque cell

// The longest sample line: "$S," + 10-digit ms + ",m,pwm,a,n" + ",adc" per sensor +
// the optional fields + "*HH\n" (32 bytes + 5 per sensor for fewer than 10 sensors, 4-digit
// counts); the widths of the optional channels count only when measured.
#define OPTIONAL_DIGITS (OPT_RPM_DIGITS + OPT_MV_DIGITS + OPT_MA_DIGITS + OPT_TORQUE_DIGITS)
#ifdef HAVE_RPM
#define OPT_RPM_DIGITS 6
#else
#define OPT_RPM_DIGITS 0
#endif
#ifdef HAVE_VOLTAGE
#define OPT_MV_DIGITS 5
#else
#define OPT_MV_DIGITS 0
#endif
#ifdef HAVE_CURRENT
#define OPT_MA_DIGITS 6
#else
#define OPT_MA_DIGITS 0
#endif
#ifdef HAVE_TORQUE
#define OPT_TORQUE_DIGITS 8
#else
#define OPT_TORQUE_DIGITS 0
#endif
#define SAMPLE_LINE_MAX_BYTES (32UL + 5UL * SENSORS + OPTIONAL_DIGITS)
// The shortest stream period the link carries: a whole sample line in one period.
#define STREAM_MIN_MS \
  ((SAMPLE_LINE_MAX_BYTES * UART_BITS_PER_BYTE * 1000UL + BAUD - 1) / BAUD)

const uint8_t ESC_PINS[MOTORS] = {2, 3, 5, 6};
const uint8_t FSR_PINS[MOTORS * SENSORS_PER_MOTOR] = {A0, A1, A2, A3, A4, A5, A6, A7};

// --- ESC pulses: a Timer1 servo driver --------------------------------------------------
// Timer1 runs free in 0.5 us ticks (prescaler 8 at 16 MHz). A frame is the channels' pulses
// one after another, then low until SERVO_FRAME_US (50 Hz, as the Arduino Servo library).
// Each compare match ends one pulse and starts the next, and the next compare is set from
// this one (not from the counter's present value). The interrupt is entered a varying time
// after its compare (another interrupt running, the serial port's above all: at times more
// than 12 us), so the ISR holds its pin edges until SERVO_EDGE_TICKS after the compare:
// every edge is then that fixed time late and the widths are the compare intervals to
// within 0.5 us. Without it the widths jittered by +-7 us, which moves a motor's thrust by
// ~1 % of its range from frame to frame; the force sensors' hysteresis turns such jitter
// into readings off their loading branch (the thrust curves measured 1-2 % off).
// A new width takes effect at that
// channel's next pulse; servoRestartFrame() ends the frame (a pulse under way is cut short,
// which an ESC takes as no throttle) and starts a new one at once, so that a stop reaches
// every ESC within the next pulses instead of up to a 20 ms frame later.
#define SERVO_FRAME_US 20000UL
#define SERVO_PRESCALER 8UL
#define SERVO_TICKS_PER_US (F_CPU / SERVO_PRESCALER / 1000000UL)
#define SERVO_FRAME_TICKS ((uint16_t)(SERVO_FRAME_US * SERVO_TICKS_PER_US))
#define SERVO_RESTART_TICKS 32  // 16 us: time for the ISR to be entered after a restart
#define SERVO_EDGE_TICKS 48  // 24 us: longer than the ISR's worst entry latency
#define SERVO_IDLE (-1)

static volatile uint8_t *servoPort[MOTORS];
static uint8_t servoMask[MOTORS];
static volatile uint16_t servoTicks[MOTORS];
static volatile int8_t servoChannel = SERVO_IDLE;
static volatile uint16_t servoFrameStart;

void servoWrite(uint8_t channel, int us) {
  uint16_t ticks = (uint16_t)us * SERVO_TICKS_PER_US;
  uint8_t sreg = SREG;
  cli();
  servoTicks[channel] = ticks;
  SREG = sreg;
}

void servoBegin(int us) {
  for (uint8_t i = 0; i < MOTORS; i++) {
    pinMode(ESC_PINS[i], OUTPUT);
    digitalWrite(ESC_PINS[i], LOW);
    servoPort[i] = portOutputRegister(digitalPinToPort(ESC_PINS[i]));
    servoMask[i] = digitalPinToBitMask(ESC_PINS[i]);
    servoWrite(i, us);
  }
  uint8_t sreg = SREG;
  cli();
  TCCR1A = 0;
  TCCR1B = _BV(CS11);  // normal mode, clk/8
  TCNT1 = 0;
  OCR1A = SERVO_RESTART_TICKS;
  TIFR1 = _BV(OCF1A);
  TIMSK1 |= _BV(OCIE1A);
  SREG = sreg;
}

void servoRestartFrame() {
  uint8_t sreg = SREG;
  cli();
  for (uint8_t i = 0; i < MOTORS; i++) *servoPort[i] &= ~servoMask[i];  // cut a pulse short
  servoChannel = SERVO_IDLE;
  OCR1A = TCNT1 + SERVO_RESTART_TICKS;
  SREG = sreg;
}

ISR(TIMER1_COMPA_vect) {
  static uint8_t nowhere;  // the pin "cleared" at a frame's start, the pin "set" at its end
  int8_t ch = servoChannel;
  int8_t next = ch + 1;
  volatile uint8_t *offPort = ch != SERVO_IDLE ? servoPort[ch] : &nowhere;
  uint8_t offMask = ch != SERVO_IDLE ? servoMask[ch] : 0;
  volatile uint8_t *onPort = next < MOTORS ? servoPort[next] : &nowhere;
  uint8_t onMask = next < MOTORS ? servoMask[next] : 0;
  // One pulse ends and the next starts in back-to-back stores, SERVO_EDGE_TICKS after the
  // compare whenever the ISR was entered: the widths are the compare intervals.
  // The low byte alone is polled (a 5-cycle loop, so the edge comes within 0.3 us of its
  // tick): the ISR is entered less than SERVO_EDGE_TICKS (< 128) after the compare.
  uint8_t edge = (uint8_t)OCR1A + SERVO_EDGE_TICKS;
  while ((int8_t)(TCNT1L - edge) < 0) {
  }
  *offPort &= ~offMask;
  *onPort |= onMask;
  if (next < MOTORS) {
    if (next == 0) servoFrameStart = OCR1A;
    OCR1A += servoTicks[next];
    servoChannel = next;
  } else {
    servoChannel = SERVO_IDLE;
    // The frame's end, or at once if the pulses overran it (modular 16-bit arithmetic).
    uint16_t end = servoFrameStart + SERVO_FRAME_TICKS;
    uint16_t soonest = TCNT1 + SERVO_RESTART_TICKS;
    OCR1A = (int16_t)(end - soonest) > 0 ? end : soonest;
  }
}

// --- rig state ------------------------------------------------------------------------
int pwmUs[MOTORS];
int activeMotor = 0;
bool inSession = false;
bool armed = false;
bool latched = false;
unsigned long lastValidMs = 0;
unsigned long nextReadyMs = 0;
unsigned long streamPeriodMs = 0;
unsigned long nextSampleMs = 0;
char line[LINE_MAX];
uint8_t lineLen = 0;
bool lineOverflow = false;

uint8_t checksumOf(const char *body, size_t n) {
  uint8_t x = 0;
  for (size_t i = 0; i < n; i++) x ^= (uint8_t)body[i];
  return x;
}

// Send "$BODY*HH\n".
void sendBody(const char *body) {
  char tail[5];
  snprintf(tail, sizeof(tail), "*%02X", checksumOf(body, strlen(body)));
  Serial.write('$');
  Serial.print(body);
  Serial.print(tail);
  Serial.write('\n');
}

void sendErr(const char *code, const char *detail) {
  char body[80];
  if (detail && detail[0]) snprintf(body, sizeof(body), "ERR,%s,%s", code, detail);
  else snprintf(body, sizeof(body), "ERR,%s", code);
  sendBody(body);
}

void stopAll() {
  for (int i = 0; i < MOTORS; i++) {
    pwmUs[i] = PWM_MIN_US;
    servoWrite(i, PWM_MIN_US);
  }
  servoRestartFrame();
  armed = false;
}

bool anyOtherRunning(int motor) {
  for (int i = 0; i < MOTORS; i++)
    if (i + 1 != motor && pwmUs[i] > PWM_MIN_US) return true;
  return false;
}

// Split the body in place on commas; returns the field count.
int splitFields(char *body, char *fields[], int maxFields) {
  int n = 0;
  fields[n++] = body;
  for (char *c = body; *c && n < maxFields; c++) {
    if (*c == ',') {
      *c = '\0';
      fields[n++] = c + 1;
    }
  }
  return n;
}

bool parseInt(const char *text, long lo, long hi, long *out) {
  if (!*text) return false;
  char *end;
  long v = strtol(text, &end, 10);
  if (*end || v < lo || v > hi) return false;
  *out = v;
  return true;
}

// Fields (type included) of each host message; 0 for a type the host does not send.
int fieldCount(const char *type) {
  if (!strcmp(type, "ARM") || !strcmp(type, "DISARM")) return 1;
  if (!strcmp(type, "HELLO") || !strcmp(type, "PING") || !strcmp(type, "STREAM") ||
      !strcmp(type, "LOAD"))
    return 2;
  if (!strcmp(type, "PWM")) return 3;
  return 0;
}

bool validLoad(const char *text) {
  if (!strcmp(text, "OFF")) return true;
  if (!*text) return false;
  char *end;
  double grams = strtod(text, &end);
  return !*end && grams >= 0.0 && grams <= LOAD_FIELD_MAX_G;
}

void startSession() {
  stopAll();
  inSession = true;
  latched = false;
  streamPeriodMs = 0;
  activeMotor = 0;
  lastValidMs = millis();
  char ver[80];
  const char *fields =
#if defined(HAVE_RPM) || defined(HAVE_VOLTAGE) || defined(HAVE_CURRENT) || defined(HAVE_TORQUE)
      ""
#ifdef HAVE_RPM
      "R"
#endif
#ifdef HAVE_VOLTAGE
      "V"
#endif
#ifdef HAVE_CURRENT
      "I"
#endif
#ifdef HAVE_TORQUE
      "T"
#endif
#else
      "-"
#endif
      ;
  snprintf(ver, sizeof(ver), "VER,%d,%s,%d,%d,%ld,%d,%s", PROTOCOL_VERSION, FIRMWARE, MOTORS,
           SENSORS_PER_MOTOR, R_M_OHM, ADC_MAX, fields);
  sendBody(ver);
}

// Checks in the order bench/board.py makes them: the message's form (UNKNOWN, MALFORMED),
// then HELLO, then the session, then what the command asks.
void handleBody(char *body) {
  char *f[8];
  int n = splitFields(body, f, 8);
  int want = fieldCount(f[0]);
  if (!want) return sendErr("UNKNOWN", f[0]);
  if (n != want) return sendErr("MALFORMED", "field count");
  bool hello = !strcmp(f[0], "HELLO"), ping = !strcmp(f[0], "PING");
  bool stream = !strcmp(f[0], "STREAM"), load = !strcmp(f[0], "LOAD");
  bool pwm = !strcmp(f[0], "PWM");
  long v = 0, m = 0;
  if ((hello || ping) && !parseInt(f[1], 0, LONG_FIELD_MAX, &v))
    return sendErr("MALFORMED", "not a count");
  if (stream && !parseInt(f[1], 0, STREAM_FIELD_MAX_MS, &v))
    return sendErr("MALFORMED", "STREAM period");
  if (load && !validLoad(f[1])) return sendErr("MALFORMED", "LOAD grams");
  if (pwm && (!parseInt(f[1], 1, MOTOR_FIELD_MAX, &m) ||
              !parseInt(f[2], PWM_FIELD_MIN, PWM_FIELD_MAX, &v)))
    return sendErr("MALFORMED", "PWM motor us");
  if (hello) {
    if (v != PROTOCOL_VERSION) return sendErr("VERSION", "board speaks 1");
    return startSession();
  }
  if (!inSession) return sendErr("NO_SESSION", "send HELLO first");
  lastValidMs = millis();  // a valid host line feeds the watchdog
  if (ping) return;
  if (!strcmp(f[0], "ARM")) {
    armed = true;
    latched = false;
    return sendBody("ACK,ARM");
  }
  if (!strcmp(f[0], "DISARM")) {
    stopAll();
    return sendBody("ACK,DISARM");
  }
  if (stream) {
    // A period shorter than a sample line takes on the wire is raised to the shortest the
    // link carries; the ACK says which period the board holds.
    if (v && v < (long)STREAM_MIN_MS) v = STREAM_MIN_MS;
    streamPeriodMs = v;
    nextSampleMs = millis();
    char ack[24];
    snprintf(ack, sizeof(ack), "ACK,STREAM,%ld", v);
    return sendBody(ack);
  }
  if (load) return sendErr("UNSUPPORTED", "place the weights by hand");
  // PWM,motor,us
  if (m > MOTORS) return sendErr("RANGE", "motor not on this rig");
  if (v < PWM_MIN_US || v > PWM_MAX_US) return sendErr("RANGE", "pwm outside 1000..2000");
  if (v > PWM_MIN_US) {
    if (!armed) return sendErr(latched ? "LATCHED" : "NOT_ARMED", "send ARM first");
    if (anyOtherRunning(m)) return sendErr("BUSY", "another motor is running");
  }
  pwmUs[m - 1] = v;
  servoWrite(m - 1, v);
  activeMotor = m;
  char ack[24];
  snprintf(ack, sizeof(ack), "ACK,PWM,%ld,%ld", m, v);
  sendBody(ack);
}

void handleLine(char *raw, uint8_t len) {
  if (len == 0) return;
  if (raw[0] != '$') return sendErr("FRAMING", "no leading dollar sign");
  char *star = strrchr(raw, '*');
  if (!star || (raw + len) - star - 1 < 2) return sendErr("TRUNCATED", "no checksum");
  if ((raw + len) - star - 1 > 2) return sendErr("FRAMING", "bytes after checksum");
  for (char *c = raw + 1; c < star; c++)
    if (*c < 0x20 || *c > 0x7E || *c == '$' || *c == '*')
      return sendErr("FRAMING", "reserved or unprintable byte");
  char *hexEnd;
  long want = strtol(star + 1, &hexEnd, 16);
  if (*hexEnd) return sendErr("FRAMING", "checksum is not hex");
  if (checksumOf(raw + 1, star - raw - 1) != want) return sendErr("CHECKSUM", "");
  *star = '\0';
  handleBody(raw + 1);
}

void sendSample(unsigned long now) {
  char body[LINE_MAX];
  int m = activeMotor;
  int k = snprintf(body, sizeof(body), "S,%lu,%d,%d,%d,%d", now, m,
                   m ? pwmUs[m - 1] : PWM_MIN_US, armed ? 1 : 0, MOTORS * SENSORS_PER_MOTOR);
  for (int i = 0; i < MOTORS * SENSORS_PER_MOTOR; i++)
    k += snprintf(body + k, sizeof(body) - k, ",%d", analogRead(FSR_PINS[i]));
  // Optional channels: empty when not measured (rpm, mV, mA, uN*m).
  k += snprintf(body + k, sizeof(body) - k, ",,,,");
  sendBody(body);
}

// Everything the loop does is due at a millisecond tick (Timer0), a received byte or a sent
// one, so the CPU idles until the next interrupt instead of spinning. Interrupts are off
// from the check to the sleep instruction (sei takes effect after the next instruction), so
// a byte that arrives in between wakes the sleep rather than waiting for the next tick.
void idleUntilInterrupt() {
  set_sleep_mode(SLEEP_MODE_IDLE);
  cli();
  if (!Serial.available()) {
    sleep_enable();
    sei();
    sleep_cpu();
    sleep_disable();
  }
  sei();
}

// The Arduino core starts every timer for analogWrite(); this sketch uses Timer0 (millis)
// and Timer1 (servo pulses) only, so the others are stopped: no interrupts or output
// compares from them (and a simulator has no timers to run for them).
void stopUnusedTimers() {
#ifdef TCCR2B
  TCCR2B = 0;
#endif
#ifdef TCCR3B
  TCCR3B = 0;
#endif
#ifdef TCCR4B
  TCCR4B = 0;
#endif
#ifdef TCCR5B
  TCCR5B = 0;
#endif
}

void setup() {
  for (int i = 0; i < MOTORS; i++) pwmUs[i] = PWM_MIN_US;
  stopUnusedTimers();
  servoBegin(PWM_MIN_US);
  Serial.begin(BAUD);
  nextReadyMs = millis();
}

void loop() {
  unsigned long now = millis();
  while (Serial.available()) {
    char c = (char)Serial.read();
    if (c == '\n') {
      if (lineOverflow) sendErr("FRAMING", "line too long");
      else {
        if (lineLen && line[lineLen - 1] == '\r') lineLen--;
        line[lineLen] = '\0';
        handleLine(line, lineLen);
      }
      lineLen = 0;
      lineOverflow = false;
    } else if (lineLen < LINE_MAX - 1) {
      line[lineLen++] = c;
    } else {
      lineOverflow = true;
    }
  }
  now = millis();
  if (!inSession && now >= nextReadyMs) {
    char ready[32];
    snprintf(ready, sizeof(ready), "READY,%d,%s", PROTOCOL_VERSION, FIRMWARE);
    sendBody(ready);
    nextReadyMs = now + READY_REPEAT_MS;
  }
  if (armed && now - lastValidMs >= WATCHDOG_MS) {
    stopAll();
    latched = true;
    char wdt[24];
    snprintf(wdt, sizeof(wdt), "WDT,%lu", now);
    sendBody(wdt);
  }
#if defined(USBCON)
  // Native USB: the host closing the port drops DTR; stop at once.
  if (armed && !Serial) {
    stopAll();
    inSession = false;
  }
#endif
  if (streamPeriodMs && now >= nextSampleMs) {
    nextSampleMs += streamPeriodMs;
    if (nextSampleMs < now) nextSampleMs = now + streamPeriodMs;
    sendSample(now);
  }
  idleUntilInterrupt();
}
