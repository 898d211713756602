// Reference firmware of the thrust rig: the board side of docs/bench_protocol.md.
//
// Board: an Arduino Mega 2560 (8 analog inputs for 4 motors x 2 FSR-402 pucks) or any
// Arduino-class board with enough analog pins. Each FSR is in a voltage divider: FSR from
// +5 V to the analog pin, R_M from the pin to ground, so Vout = Vcc * R_M / (R_M + R_FSR).
// ESCs on the Servo pins below. Optional channels are compiled in with the HAVE_* macros.
//
// The same behaviour is implemented in Python by bench/board.py (the virtual rig); keep
// them in step. Protocol version 1.
//
// Safety: the motors are at the minimum PWM at boot; PWM above it needs ARM; only one motor
// runs at a time; no valid host line for 500 ms while armed -> all motors to minimum,
// disarmed, "WDT" sent, and PWM refused until an explicit ARM (latched). On boards with
// native USB (Leonardo, Micro, Due native port) a closed port (DTR drop) stops at once.

#include <Servo.h>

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
#define BAUD 115200

// #define HAVE_RPM      // optical tachometer on an interrupt pin
// #define HAVE_VOLTAGE  // battery divider on A8
// #define HAVE_CURRENT  // current sensor on A9
// #define HAVE_TORQUE   // HX711 torque cell

const uint8_t ESC_PINS[MOTORS] = {2, 3, 5, 6};
const uint8_t FSR_PINS[MOTORS * SENSORS_PER_MOTOR] = {A0, A1, A2, A3, A4, A5, A6, A7};

Servo escs[MOTORS];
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
    escs[i].writeMicroseconds(PWM_MIN_US);
  }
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

void handleBody(char *body) {
  char *f[8];
  int n = splitFields(body, f, 8);
  long v, m;
  if (!strcmp(f[0], "HELLO")) {
    if (n != 2 || !parseInt(f[1], 0, 1000, &v)) return sendErr("MALFORMED", "HELLO version");
    if (v != PROTOCOL_VERSION) return sendErr("VERSION", "board speaks 1");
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
    return sendBody(ver);
  }
  if (!inSession) return sendErr("NO_SESSION", "send HELLO first");
  bool known = !strcmp(f[0], "PING") || !strcmp(f[0], "ARM") || !strcmp(f[0], "DISARM") ||
               !strcmp(f[0], "PWM") || !strcmp(f[0], "STREAM") || !strcmp(f[0], "LOAD");
  if (!known) return sendErr("UNKNOWN", f[0]);
  lastValidMs = millis();  // a valid host line feeds the watchdog
  if (!strcmp(f[0], "PING")) return;
  if (!strcmp(f[0], "ARM")) {
    armed = true;
    latched = false;
    return sendBody("ACK,ARM");
  }
  if (!strcmp(f[0], "DISARM")) {
    stopAll();
    return sendBody("ACK,DISARM");
  }
  if (!strcmp(f[0], "STREAM")) {
    if (n != 2 || !parseInt(f[1], 0, 60000, &v)) return sendErr("MALFORMED", "STREAM period");
    streamPeriodMs = v;
    nextSampleMs = millis();
    char ack[24];
    snprintf(ack, sizeof(ack), "ACK,STREAM,%ld", v);
    return sendBody(ack);
  }
  if (!strcmp(f[0], "LOAD")) return sendErr("UNSUPPORTED", "place the weights by hand");
  // PWM,motor,us
  if (n != 3 || !parseInt(f[1], 1, MOTORS, &m) || !parseInt(f[2], 800, 2200, &v))
    return sendErr("MALFORMED", "PWM motor us");
  if (v < PWM_MIN_US || v > PWM_MAX_US) return sendErr("RANGE", "pwm outside 1000..2000");
  if (v > PWM_MIN_US) {
    if (!armed) return sendErr(latched ? "LATCHED" : "NOT_ARMED", "send ARM first");
    if (anyOtherRunning(m)) return sendErr("BUSY", "another motor is running");
  }
  pwmUs[m - 1] = v;
  escs[m - 1].writeMicroseconds(v);
  activeMotor = m;
  char ack[24];
  snprintf(ack, sizeof(ack), "ACK,PWM,%ld,%ld", m, v);
  sendBody(ack);
}

void handleLine(char *raw, uint8_t len) {
  if (len == 0) return;
  if (raw[0] != '$') return sendErr("FRAMING", "no leading $");
  char *star = strrchr(raw, '*');
  if (!star || (raw + len) - star - 1 < 2) return sendErr("TRUNCATED", "no checksum");
  if ((raw + len) - star - 1 > 2) return sendErr("FRAMING", "bytes after checksum");
  long want = strtol(star + 1, NULL, 16);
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

void setup() {
  for (int i = 0; i < MOTORS; i++) {
    escs[i].attach(ESC_PINS[i]);
    escs[i].writeMicroseconds(PWM_MIN_US);
    pwmUs[i] = PWM_MIN_US;
  }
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
}
