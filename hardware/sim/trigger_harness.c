/*
 * trigger_harness: runs the trigger firmware's ELF on simavr's ATmega328P (an Arduino Nano:
 * 16 MHz, AVcc = 5 V), drives ADC0 from a voltage trace and records what the firmware does.
 *
 *     trigger_harness <firmware.elf> <trace.txt> <seconds> <events.txt>
 *
 * trace.txt: the IR sensor's output voltage against simulated time, sampled uniformly:
 *     first line  "<step_s> <n>", then n lines of volts (sample i is at i * step_s; linear in between,
 *     held at the last value after the end). The trace is written by hardware/check_firmware.py, which
 *     owns the sensor model and the scripted trigger pull; this program knows nothing of either.
 *
 * ADC input: simavr converts the value last raised on an ADC input IRQ when ADCL is read; a real
 * ATmega samples its input when the conversion starts (the sample-and-hold closes 1.5 ADC clocks
 * after ADSC). So at every conversion start (the ADC's OUT_TRIGGER IRQ) the harness raises ADC0 with
 * the trace's voltage at that instant, in millivolts (simavr's unit), and the value is held for the
 * conversion as it would be on the chip.
 *
 * events.txt: one line per event, in simulated order (cycle = CPU cycles since reset, 16 per us):
 *     "A <cycle> <channel> <mV>"   an ADC conversion started on single-ended <channel>; ADC0 got <mV>
 *     "U <cycle> <byte>"           the firmware wrote <byte> (decimal) to UART0's data register
 *     "E <cycle> <reason>"         the end: "time" (the requested seconds ran out), or simavr's CPU
 *                                  state ("done": the program ended or slept with interrupts off,
 *                                  "crashed": an illegal instruction or a bad jump)
 * The exit status is 0 for "time", 1 for usage or I/O errors, 2 for a firmware that stopped early.
 */
#include <errno.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "avr_adc.h"
#include "avr_uart.h"
#include "sim_avr.h"
#include "sim_elf.h"

#define MCU "atmega328p"
#define F_CPU_HZ 16000000UL
#define VCC_MV 5000 /* the Nano's supply: AVcc is the ADC reference (Arduino's DEFAULT) */

static FILE *events;
static double trace_step_s;
static double *trace_v;
static size_t trace_n;
static avr_irq_t *adc0_irq;

static double trace_at(double t) {
  if (t <= 0.0) return trace_v[0];
  double x = t / trace_step_s;
  size_t i = (size_t)x;
  if (i + 1 >= trace_n) return trace_v[trace_n - 1];
  double f = x - (double)i;
  return trace_v[i] * (1.0 - f) + trace_v[i + 1] * f;
}

static void on_adc_start(struct avr_irq_t *irq, uint32_t value, void *param) {
  (void)irq;
  avr_t *avr = (avr_t *)param;
  union {
    avr_adc_mux_t mux;
    uint32_t v;
  } e = {.v = value};
  double volts = trace_at((double)avr->cycle / (double)F_CPU_HZ);
  long mv = lround(volts * 1000.0);
  if (mv < 0) mv = 0;
  avr_raise_irq(adc0_irq, (uint32_t)mv);
  int channel = e.mux.kind == ADC_MUX_SINGLE ? (int)e.mux.src : -1;
  fprintf(events, "A %llu %d %ld\n", (unsigned long long)avr->cycle, channel, mv);
}

static void on_uart_byte(struct avr_irq_t *irq, uint32_t value, void *param) {
  (void)irq;
  avr_t *avr = (avr_t *)param;
  fprintf(events, "U %llu %u\n", (unsigned long long)avr->cycle, (unsigned)(value & 0xff));
}

/* The firmware never sleeps; if a variant does, simulated time must not cost wall time (simavr's
 * default sleep callback usleep()s for the sleeping cycles). */
static void no_wall_sleep(avr_t *avr, avr_cycle_count_t how_long) {
  (void)avr;
  (void)how_long;
}

static int read_trace(const char *path) {
  FILE *f = fopen(path, "r");
  if (!f) {
    fprintf(stderr, "trigger_harness: %s: %s\n", path, strerror(errno));
    return -1;
  }
  if (fscanf(f, "%lf %zu", &trace_step_s, &trace_n) != 2 || trace_step_s <= 0 || trace_n < 2) {
    fprintf(stderr, "trigger_harness: %s: first line must be '<step_s> <n>' with step > 0, n >= 2\n", path);
    fclose(f);
    return -1;
  }
  trace_v = calloc(trace_n, sizeof *trace_v);
  for (size_t i = 0; i < trace_n; i++) {
    if (fscanf(f, "%lf", &trace_v[i]) != 1 || !(trace_v[i] >= 0.0 && trace_v[i] <= VCC_MV / 1000.0)) {
      fprintf(stderr, "trigger_harness: %s: value %zu missing or outside [0, %.1f] V\n", path, i,
              VCC_MV / 1000.0);
      fclose(f);
      return -1;
    }
  }
  fclose(f);
  return 0;
}

int main(int argc, char **argv) {
  if (argc != 5) {
    fprintf(stderr, "usage: %s <firmware.elf> <trace.txt> <seconds> <events.txt>\n", argv[0]);
    return 1;
  }
  double seconds = atof(argv[3]);
  if (!(seconds > 0)) {
    fprintf(stderr, "trigger_harness: seconds must be > 0, got %s\n", argv[3]);
    return 1;
  }
  if (read_trace(argv[2])) return 1;

  elf_firmware_t fw;
  memset(&fw, 0, sizeof fw);
  if (elf_read_firmware(argv[1], &fw)) {
    fprintf(stderr, "trigger_harness: cannot read ELF %s\n", argv[1]);
    return 1;
  }
  /* An Arduino build carries no .mmcu section: the board is the Nano's, whatever the ELF says. */
  if (fw.mmcu[0] && strcmp(fw.mmcu, MCU)) {
    fprintf(stderr, "trigger_harness: %s is built for %s, not %s\n", argv[1], fw.mmcu, MCU);
    return 1;
  }
  strcpy(fw.mmcu, MCU);
  fw.frequency = F_CPU_HZ;
  fw.vcc = fw.avcc = fw.aref = VCC_MV;

  avr_t *avr = avr_make_mcu_by_name(MCU);
  if (!avr) {
    fprintf(stderr, "trigger_harness: simavr has no %s core\n", MCU);
    return 1;
  }
  avr_init(avr);
  avr->log = LOG_WARNING;
  avr_load_firmware(avr, &fw);
  avr->sleep = no_wall_sleep;

  events = fopen(argv[4], "w");
  if (!events) {
    fprintf(stderr, "trigger_harness: %s: %s\n", argv[4], strerror(errno));
    return 1;
  }
  /* UART0: the bytes only, not simavr's own console echo of them */
  uint32_t flags = 0;
  avr_ioctl(avr, AVR_IOCTL_UART_GET_FLAGS('0'), &flags);
  flags &= ~AVR_UART_FLAG_STDIO;
  avr_ioctl(avr, AVR_IOCTL_UART_SET_FLAGS('0'), &flags);
  avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUTPUT), on_uart_byte,
                          avr);
  adc0_irq = avr_io_getirq(avr, AVR_IOCTL_ADC_GETIRQ, ADC_IRQ_ADC0);
  avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_ADC_GETIRQ, ADC_IRQ_OUT_TRIGGER), on_adc_start, avr);
  avr_raise_irq(adc0_irq, (uint32_t)lround(trace_at(0.0) * 1000.0));

  avr_cycle_count_t end = (avr_cycle_count_t)(seconds * (double)F_CPU_HZ);
  int state = cpu_Running;
  while (avr->cycle < end) {
    state = avr_run(avr);
    if (state == cpu_Done || state == cpu_Crashed) break;
  }
  const char *reason = avr->cycle >= end ? "time" : state == cpu_Crashed ? "crashed" : "done";
  fprintf(events, "E %llu %s\n", (unsigned long long)avr->cycle, reason);
  if (fclose(events)) {
    fprintf(stderr, "trigger_harness: %s: %s\n", argv[4], strerror(errno));
    return 1;
  }
  return strcmp(reason, "time") ? 2 : 0;
}
