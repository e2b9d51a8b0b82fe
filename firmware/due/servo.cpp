/* Servo on the PWM controller (datasheet 38): channel clock MCK/32 = 2.625 MHz, period 52,500 counts (50 Hz),
 * output high for the duty (CPOL = 1); the pulse width changes at the next period (CDTYUPD). */
#include "Servo.h"

#include "due_pins.h"
#include "sam3x8e.h"

#define SERVO_HZ 50u
#define COUNTS_PER_S (F_CPU / 32u)

static uint32_t counts_of(int us) { return (uint32_t)us * (COUNTS_PER_S / 1000u) / 1000u; }

uint8_t Servo::attach(int pin, int min_pulse_us, int max_pulse_us)
{
    const due_pin_t *p = due_pin((uint32_t)pin);
    if (!p || p->pwm == 255u) return 255u;
    channel = p->pwm;
    min_us = (uint16_t)min_pulse_us;
    max_us = (uint16_t)max_pulse_us;
    PMC_PCER0 = 1u << ID_PIOC;
    PMC_PCER1 = 1u << (ID_PWM - 32u);
    PIO_PDR(p->port) = 1u << p->bit;
    PIO_ABSR(p->port) |= 1u << p->bit; /* peripheral B: PWML */
    PWM_DIS = 1u << channel;
    PWM_CMR(channel) = PWM_CMR_CPRE_MCK_DIV_32 | PWM_CMR_CPOL;
    PWM_CPRD(channel) = COUNTS_PER_S / SERVO_HZ;
    PWM_CDTY(channel) = counts_of(min_us);
    PWM_ENA = 1u << channel;
    return channel;
}

void Servo::writeMicroseconds(int us)
{
    if (channel == 255u) return;
    if (us < min_us) us = min_us;
    if (us > max_us) us = max_us;
    PWM_CDTYUPD(channel) = counts_of(us);
}
