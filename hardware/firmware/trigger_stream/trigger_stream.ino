// vil trigger stream: samples the GP2Y0A51SK0F IR distance sensor behind the handheld gripper's
// trigger and prints one line per sample over USB serial:
//
//     <device_time_us>,<raw>\n        e.g. "1234567,412"
//
// device_time_us: micros() at the sample (unsigned 32 bit; wraps after ~71 minutes: the host parser
// refuses a log whose time goes backwards, so keep one recording shorter than that or restart the board).
// raw: the mean of 4 ADC conversions (counts; 10-bit on AVR boards, 12-bit on RP2040/ESP32).
// A header comment line "# vil-trigger v1 hz=<rate> adc_bits=<bits>" is printed once at start-up.
//
// Board: any Arduino-compatible microcontroller with an ADC (tested design: Arduino Nano / RP2040).
// Build: Arduino IDE or `arduino-cli compile --fqbn arduino:avr:nano hardware/firmware/trigger_stream`.
// CI: `make firmware-check` (hardware/check_firmware.py) builds it for the Nano with Debian's avr-gcc and
// Arduino AVR core (-Werror), runs it in simavr against a modelled sensor and checks its output with the
// host-side parser (vil/hardware/trigger_log.py) and calibration. Only the AVR (10-bit) branch is built.

const int SENSOR_PIN = A0;
const unsigned long PERIOD_US = 25000;  // 40 Hz (the issue asks for >= 30 Hz)
const int OVERSAMPLE = 4;
#if defined(ARDUINO_ARCH_RP2040) || defined(ESP32)
const int ADC_BITS = 12;
#else
const int ADC_BITS = 10;
#endif

unsigned long next_us;

void setup() {
  Serial.begin(115200);
#if defined(ARDUINO_ARCH_RP2040) || defined(ESP32)
  analogReadResolution(ADC_BITS);
#endif
  while (!Serial) {
  }
  Serial.print("# vil-trigger v1 hz=");
  Serial.print(1000000UL / PERIOD_US);
  Serial.print(" adc_bits=");
  Serial.println(ADC_BITS);
  next_us = micros();
}

void loop() {
  if ((long)(micros() - next_us) < 0) return;
  unsigned long t = micros();
  next_us += PERIOD_US;
  long sum = 0;
  for (int i = 0; i < OVERSAMPLE; i++) sum += analogRead(SENSOR_PIN);
  Serial.print(t);
  Serial.print(',');
  Serial.println(sum / OVERSAMPLE);
}
