/* The board interface: everything the portable core needs from a board, and nothing of the
 * protocol. A board (board/linux, board/stm32g474, the test boards) implements these and calls
 * the core's entry points (bridge.h). Times are microseconds on a free-running 32-bit counter
 * (differences are taken unsigned; it wraps every 71.6 minutes). */
#ifndef BOARD_H
#define BOARD_H

#include <stdbool.h>
#include <stdint.h>

#include "bridge_proto.h"

/* board_inputs() bits: the digital inputs the bridge reports. The power unit's contacts (0x04 up)
 * are each set when the contact is in its healthy state, so that a broken wire reads unsafe. */
#define BOARD_IN_ESTOP 0x01u        /* the e-stop loop is open */
#define BOARD_IN_SUPPLY_LOW 0x02u   /* the supply pressure switch reads low */
#define BOARD_IN_GATE_CLOSED 0x04u  /* the gate / door interlock is closed */
#define BOARD_IN_RUN_KEY 0x08u      /* the maintenance key is at RUN */
#define BOARD_IN_PUMP_RUNNING 0x10u /* the pump contactor's auxiliary contact: pulled in */
#define BOARD_IN_FILTER_OK 0x20u    /* the filter's differential-pressure switch: not clogged */
#define BOARD_IN_OIL_TEMP_OK 0x40u  /* the tank thermostat: oil below its switch temperature */

/* One simultaneous sample of the analog inputs, as codes of the protocol's width (16 bits). */
struct board_sample {
    uint16_t length[BP_VALVES];
    uint16_t pressure[BP_VALVES];
    uint16_t supply;            /* the power unit's supply pressure transducer */
    uint16_t oil_temperature;   /* the tank's oil temperature sensor */
};

/* Events the core reports (for a log; a board may ignore them). */
enum bridge_event {
    EV_WATCHDOG_TRIP,   /* a: µs since the last command, b: the limit in µs */
    EV_REARMED,         /* the watchdog latch cleared by a command with enable clear */
    EV_CONFIG,          /* a: the watchdog time in µs */
    EV_CONFIG_REFUSED,  /* a: the version asked for, b: the version spoken */
    EV_SHUTDOWN,        /* a: enum shutdown_reason */
    EV_COMMAND_REFUSED, /* a command asked for outputs its version does not carry; a: seq, b: version */
};

/* Amplifier enable output (the relay / driver enable in series with the e-stop loop). */
void board_amp_enable(bool on);
/* The power unit's two outputs: the pump contactor's coil, and the dump valve's solenoid (energised:
 * the valve held closed; de-energised it opens, so that a dead output fails safe). The core calls it
 * only once a host has configured a version that carries them; a board drives both off at reset. */
void board_power_outputs(bool pump_run, bool dump_closed);
/* Write the six valve D/A codes (protocol codes, BP_DAC_BITS wide; the board scales them). */
void board_dac_write(const uint16_t codes[BP_VALVES]);
/* Sample all analog inputs at one instant. */
void board_adc_sample(struct board_sample *out);
/* BOARD_IN_* bits, read now. */
uint32_t board_inputs(void);
/* Send one CAN frame (fd: a CAN FD frame with bit rate switch). 0 on success. */
int board_can_send(uint32_t id, const uint8_t *data, uint8_t len, bool fd);
/* Send bytes on the serial line. 0 on success. */
int board_serial_send(const uint8_t *data, uint16_t len);
/* Report an event (may do nothing). */
void board_event(enum bridge_event ev, uint32_t a, uint32_t b);

#endif
