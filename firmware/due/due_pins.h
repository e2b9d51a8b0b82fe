/* The Due's pins that the sketch uses, as SAM3X8E port bits (the Arduino Due's schematic and the datasheet's
 * pin-multiplexing tables, 9.3): a board fact, not in the SVD, so not checked by tests/firmware/test_sam3x8e.py. */
#ifndef QT_DUE_PINS_H
#define QT_DUE_PINS_H

#include "sam3x8e.h"

typedef struct {
    uint8_t pin;       /* the Due's number */
    uint32_t port;     /* PIOx_BASE */
    uint8_t bit;       /* Pxn */
    uint8_t pwm;       /* PWML channel on peripheral B, or 255 */
} due_pin_t;

static const due_pin_t due_pins[] = {
    {6, PIOC_BASE, 24, 7},   /* PC24 PWML7 */
    {7, PIOC_BASE, 23, 6},   /* PC23 PWML6 */
    {8, PIOC_BASE, 22, 5},   /* PC22 PWML5 */
    {9, PIOC_BASE, 21, 4},   /* PC21 PWML4 */
    {13, PIOB_BASE, 27, 255}, /* PB27, the "L" LED */
};

#define DUE_TWI1_PORT PIOB_BASE
#define DUE_TWI1_SDA_BIT 12u /* PB12 TWD1, peripheral A */
#define DUE_TWI1_SCL_BIT 13u /* PB13 TWCK1, peripheral A */
#define DUE_UART_PORT PIOA_BASE
#define DUE_UART_RX_BIT 8u   /* PA8 URXD, peripheral A */
#define DUE_UART_TX_BIT 9u   /* PA9 UTXD, peripheral A */

static inline const due_pin_t *due_pin(uint32_t pin)
{
    for (size_t i = 0; i < sizeof due_pins / sizeof due_pins[0]; ++i)
        if (due_pins[i].pin == pin) return &due_pins[i];
    return NULL;
}

#endif
