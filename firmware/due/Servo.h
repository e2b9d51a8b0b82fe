/* Servo on the SAM3X8E's PWM controller: a 50 Hz channel per pin (pins 6-9: PWML7-PWML4, due_pins.h), the
 * pulse in steps of 1/2.625 us (MCK/32). Only the calls the sketch makes. */
#ifndef QT_DUE_SERVO_H
#define QT_DUE_SERVO_H

#include "Arduino.h"

class Servo {
public:
    uint8_t attach(int pin, int min_us, int max_us); /* the channel, or 255 if the pin has no PWM here */
    void writeMicroseconds(int us);                  /* clamped to [min_us, max_us] */
private:
    uint8_t channel = 255;
    uint16_t min_us = 1000, max_us = 2000;
};

#endif
