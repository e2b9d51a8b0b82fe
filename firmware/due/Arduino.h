/* The sketch gate's Arduino API: the few calls firmware/quadtune_due/quadtune_due.ino makes, on the SAM3X8E's
 * registers (sam3x8e.h), so that the unchanged sketch compiles, links and is sized for the Due. Not the Arduino
 * SAM core: SerialUSB here is the UART of the programming port (PA8/PA9, 115200 8N1), not the native port's USB
 * CDC; only the pins the sketch uses exist (due_pins.h). See firmware/README.md, "The sketch gate". */
#ifndef QT_DUE_ARDUINO_H
#define QT_DUE_ARDUINO_H

#include <stddef.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#define HIGH 1
#define LOW 0
#define INPUT 0
#define OUTPUT 1

#define F_CPU 84000000u /* master clock [Hz]: 12 MHz crystal, PLLA x14 = 168 MHz, /2 */

typedef uint8_t byte;

#ifdef __cplusplus
extern "C" {
#endif
uint32_t micros(void);  /* [us] since reset, wraps after 71 minutes */
uint32_t millis(void);  /* [ms] since reset */
void pinMode(uint32_t pin, uint32_t mode);
void digitalWrite(uint32_t pin, uint32_t value);
void watchdogSetup(void);            /* called before setup(); this layer's default disables the watchdog */
void watchdogEnable(uint32_t ms);   /* reset after ms [ms] without watchdogReset (WDT_MR is write-once) */
void watchdogDisable(void);
void watchdogReset(void);
void setup(void);
void loop(void);
#ifdef __cplusplus
}

/* SerialUSB: bytes in and out through ring buffers filled and drained by the UART's interrupt. */
class UartSerial {
public:
    void begin(unsigned long baud);
    int available(void);
    int read(void);
    size_t write(const uint8_t *bytes, size_t n); /* what does not fit the buffer is dropped, never waited for */
    explicit operator bool(void) const { return ready; }
private:
    bool ready = false;
};

extern UartSerial SerialUSB;
#endif

#endif
