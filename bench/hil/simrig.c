/*
 * The rig's board in simavr: the firmware ELF runs on a simulated ATmega, its UART0 on a
 * pseudo-terminal, its analog inputs fed by the physics on the other end of a pipe, its ESC
 * pins watched for pulse widths. The physics (bench/rig_model.py, bench/fsr.py) stays in
 * Python: this program only moves numbers (bench/hil/rig.py drives it).
 *
 *   simrig ELF MCU F_CPU SERVO_PINS ADC_CHANNELS STEP_US
 *     SERVO_PINS: port letter and bit per ESC, e.g. E4,E5,E3,H3 (Mega pins 2, 3, 5, 6)
 *
 * stdout (to the physics), one line each:
 *   PORT <pty path>                                once, when the board is up
 *   S <t_us> <width_us> <end_us> ... <lines> <last_line_us>
 *                                                  every STEP_US of board time: per ESC the
 *                                                  width of its last complete pulse and the
 *                                                  board time its falling edge came; the host
 *                                                  lines delivered so far and the board time
 *                                                  the last one's newline reached the UART
 * stdin (from the physics), one line per S line:
 *   A <count 1> ... <count n>                      the ADC count each analog input is to read
 * End of stdin ends the program. The board runs at real time at most, slower when the
 * machine cannot keep up.
 */
#define _GNU_SOURCE
#include <errno.h>
#include <fcntl.h>
#include <pty.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <termios.h>
#include <time.h>
#include <unistd.h>

#include <avr_adc.h>
#include <avr_extint.h>
#include <avr_ioport.h>
#include <avr_uart.h>
#include <sim_avr.h>
#include <sim_elf.h>
#include <sim_time.h>

#define MAX_SERVOS 8
#define MAX_ADC 16
#define UART_BITS_PER_BYTE 10 /* 8N1 */
#define BAUD 115200
#define VREF_MV 5000
#define ADC_MAX 1023
#define RX_BUFFER 4096
#define TX_BUFFER 65536
#define LINE_MAX 512
#define MAX_CATCH_UP_US 5000.0 /* how far behind the wall clock the board may run fast */

static avr_t *avr;
static int master_fd;
static int servos, adcs;
static avr_irq_t *adc_irq[MAX_ADC];
static avr_irq_t *uart_in;
static avr_cycle_count_t rise_cycle[MAX_SERVOS], end_cycle[MAX_SERVOS];
static avr_cycle_count_t width_cycles[MAX_SERVOS];
static unsigned char rx[RX_BUFFER];
static size_t rx_head, rx_len;
static unsigned char tx[TX_BUFFER];
static size_t tx_len;
static int uart_xoff;
static int feeding;
static avr_cycle_count_t byte_cycles;
static unsigned long host_lines;
static avr_cycle_count_t last_line_cycle;
static struct timespec wall0;
static uint32_t step_us;
static FILE *physics; /* the protocol's stdout; simavr's own prints go to stderr */

static void die(const char *what) {
  fprintf(stderr, "simrig: %s\n", what);
  exit(2);
}

static double usec_of(avr_cycle_count_t c) { return (double)c * 1e6 / avr->frequency; }

static void on_pin(avr_irq_t *irq, uint32_t value, void *param) {
  (void)irq;
  long i = (long)param;
  if (value) {
    rise_cycle[i] = avr->cycle;
  } else if (rise_cycle[i]) {
    width_cycles[i] = avr->cycle - rise_cycle[i];
    end_cycle[i] = avr->cycle;
  }
}

static void on_uart_out(avr_irq_t *irq, uint32_t value, void *param) {
  (void)irq;
  (void)param;
  if (tx_len < TX_BUFFER) tx[tx_len++] = (unsigned char)value;
}

static void on_xon(avr_irq_t *irq, uint32_t value, void *param) {
  (void)irq;
  (void)value;
  (void)param;
  uart_xoff = 0;
}

static void on_xoff(avr_irq_t *irq, uint32_t value, void *param) {
  (void)irq;
  (void)value;
  (void)param;
  uart_xoff = 1;
}

/* One host byte per byte time on the wire, while the UART has room. */
static avr_cycle_count_t feed_byte(avr_t *a, avr_cycle_count_t when, void *param) {
  (void)a;
  (void)param;
  if (!rx_len) {
    feeding = 0;
    return 0;
  }
  if (!uart_xoff) {
    unsigned char c = rx[rx_head];
    rx_head = (rx_head + 1) % RX_BUFFER;
    rx_len--;
    avr_raise_irq(uart_in, c);
    if (c == '\n') {
      host_lines++;
      last_line_cycle = avr->cycle;
    }
  }
  return when + byte_cycles;
}

static void pump_pty(void) {
  while (rx_len < RX_BUFFER) {
    size_t tail = (rx_head + rx_len) % RX_BUFFER;
    size_t room = tail >= rx_head ? RX_BUFFER - tail : rx_head - tail;
    if (room > RX_BUFFER - rx_len) room = RX_BUFFER - rx_len;
    ssize_t got = read(master_fd, rx + tail, room);
    if (got <= 0) break;
    rx_len += (size_t)got;
  }
  if (rx_len && !feeding) {
    feeding = 1;
    avr_cycle_timer_register(avr, byte_cycles, feed_byte, NULL);
  }
  /* What the pty does not take now waits for the next step (a USB serial driver buffers
   * too); only a full buffer, a host that stopped reading, loses bytes (on_uart_out). */
  size_t sent = 0;
  while (sent < tx_len) {
    ssize_t n = write(master_fd, tx + sent, tx_len - sent);
    if (n <= 0) break;
    sent += (size_t)n;
  }
  memmove(tx, tx + sent, tx_len - sent);
  tx_len -= sent;
}

/* The board never runs ahead of the wall clock, and after a stall (the machine busy, the
 * physics late) it does not sprint to catch up either: a host's keepalive, timed in wall
 * seconds, would then look late in board time. It resumes at real time. */
static void hold_to_wall_clock(void) {
  struct timespec now;
  clock_gettime(CLOCK_MONOTONIC, &now);
  double wall_us = (now.tv_sec - wall0.tv_sec) * 1e6 + (now.tv_nsec - wall0.tv_nsec) / 1e3;
  double ahead_us = usec_of(avr->cycle) - wall_us;
  if (ahead_us < -MAX_CATCH_UP_US) {
    double shift_us = -ahead_us - MAX_CATCH_UP_US;
    long long ns = wall0.tv_nsec + (long long)(shift_us * 1e3);
    wall0.tv_sec += ns / 1000000000LL;
    wall0.tv_nsec = ns % 1000000000LL;
  } else if (ahead_us > 0) {
    struct timespec pause = {(time_t)(ahead_us / 1e6), (long)(ahead_us * 1e3) % 1000000000L};
    nanosleep(&pause, NULL);
  }
}

static avr_cycle_count_t step(avr_t *a, avr_cycle_count_t when, void *param) {
  (void)a;
  (void)param;
  pump_pty();
  fprintf(physics, "S %.1f", usec_of(avr->cycle));
  for (int i = 0; i < servos; i++)
    fprintf(physics, " %.2f %.1f", usec_of(width_cycles[i]), usec_of(end_cycle[i]));
  fprintf(physics, " %lu %.1f\n", host_lines, usec_of(last_line_cycle));
  fflush(physics);
  char line[LINE_MAX];
  if (!fgets(line, sizeof line, stdin)) _exit(0); /* the physics ended: so do we */
  char *p = line;
  if (*p++ != 'A') die("expected an A line on stdin");
  for (int i = 0; i < adcs; i++) {
    long count = strtol(p, &p, 10);
    if (count < 0) count = 0;
    if (count > ADC_MAX) count = ADC_MAX;
    /* The smallest voltage the converter reads as this count. */
    uint32_t mv = (uint32_t)((count * VREF_MV + ADC_MAX - 1) / ADC_MAX);
    avr_raise_irq(adc_irq[i], mv);
  }
  hold_to_wall_clock();
  return when + avr_usec_to_cycles(avr, step_us);
}

/* The firmware idles in SLEEP between interrupts; simavr then jumps to the next event.
 * Its default sleep callback would also pause the wall clock: the step throttle does that. */
static void no_wall_sleep(avr_t *a, avr_cycle_count_t how_long) {
  (void)a;
  (void)how_long;
}

static void open_pty(void) {
  int slave;
  char name[256];
  if (openpty(&master_fd, &slave, name, NULL, NULL) < 0) die("openpty failed");
  struct termios t;
  tcgetattr(slave, &t);
  cfmakeraw(&t);
  tcsetattr(slave, TCSANOW, &t);
  /* The slave stays open here, so the host can close and reopen the port. */
  fcntl(master_fd, F_SETFL, fcntl(master_fd, F_GETFL) | O_NONBLOCK);
  fprintf(physics, "PORT %s\n", name);
  fflush(physics);
}

int main(int argc, char **argv) {
  if (argc != 7) die("usage: simrig ELF MCU F_CPU SERVO_PINS ADC_CHANNELS STEP_US");
  physics = fdopen(dup(STDOUT_FILENO), "w");
  if (!physics || dup2(STDERR_FILENO, STDOUT_FILENO) < 0) die("cannot set up stdout");
  elf_firmware_t fw;
  memset(&fw, 0, sizeof fw);
  if (elf_read_firmware(argv[1], &fw)) die("cannot read the ELF");
  avr = avr_make_mcu_by_name(argv[2]);
  if (!avr) die("unknown MCU");
  avr_init(avr);
  avr->frequency = strtoul(argv[3], NULL, 10);
  avr->vcc = avr->avcc = avr->aref = VREF_MV;
  avr->log = LOG_ERROR;
  avr->sleep = no_wall_sleep;
  avr_load_firmware(avr, &fw);
  /* simavr polls a level-triggered external interrupt pin every cycle while it is low, even
   * masked; the firmware masks them all (ESC pins 2 and 3 are INT pins), so a low level
   * need not repeat: without this the sleeping CPU could not skip ahead. */
  for (uint8_t i = 0; avr_extint_is_strict_lvl_trig(avr, i) >= 0; i++)
    avr_extint_set_strict_lvl_trig(avr, i, 0);
  adcs = atoi(argv[5]);
  step_us = (uint32_t)atol(argv[6]);
  if (adcs < 0 || adcs > MAX_ADC || step_us == 0) die("bad ADC count or step");

  for (char *spec = strtok(argv[4], ","); spec; spec = strtok(NULL, ",")) {
    if (servos >= MAX_SERVOS || strlen(spec) != 2) die("bad servo pin list");
    avr_irq_t *pin = avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ(spec[0]), spec[1] - '0');
    if (!pin) die("no such port pin");
    avr_irq_register_notify(pin, on_pin, (void *)(long)servos);
    servos++;
  }
  for (int i = 0; i < adcs; i++) {
    adc_irq[i] = avr_io_getirq(avr, AVR_IOCTL_ADC_GETIRQ, ADC_IRQ_ADC0 + i);
    if (!adc_irq[i]) die("no such ADC channel");
  }
  uint32_t flags = 0;
  avr_ioctl(avr, AVR_IOCTL_UART_GET_FLAGS('0'), &flags);
  flags &= ~(AVR_UART_FLAG_STDIO | AVR_UART_FLAG_POLL_SLEEP);
  avr_ioctl(avr, AVR_IOCTL_UART_SET_FLAGS('0'), &flags);
  uart_in = avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_INPUT);
  avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUTPUT),
                          on_uart_out, NULL);
  avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUT_XON),
                          on_xon, NULL);
  avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUT_XOFF),
                          on_xoff, NULL);
  byte_cycles = (avr_cycle_count_t)avr->frequency * UART_BITS_PER_BYTE / BAUD;

  open_pty();
  clock_gettime(CLOCK_MONOTONIC, &wall0);
  avr_cycle_timer_register_usec(avr, step_us, step, NULL);
  for (;;) {
    int state = avr_run(avr);
    if (state == cpu_Done || state == cpu_Crashed) die("the firmware stopped");
  }
}
