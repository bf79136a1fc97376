/* The bridge: protocol v1 and v2 on one transport, the valve outputs, (v2) the power unit's
 * outputs and inputs, sample-on-command, the status heartbeat and the hardware watchdog
 * (docs/bridge-protocol.md, docs/firmware.md). It speaks v1 from reset until a CONFIG asks for
 * another version it speaks. Portable: it knows no board, it calls board.h. The board calls the entry points below, from one context
 * (its main loop), with the time now in microseconds. */
#ifndef BRIDGE_H
#define BRIDGE_H

#include <stdbool.h>
#include <stdint.h>

#include "board.h"
#include "proto.h"

enum bridge_transport { BRIDGE_SERIAL = 0, BRIDGE_CAN, BRIDGE_CAN_FD };

enum shutdown_reason {
    SHUTDOWN_WATCHDOG = 1,        /* no valid command within the watchdog time */
    SHUTDOWN_VERSION_REFUSED = 2, /* a CONFIG of a protocol version this bridge does not speak */
    SHUTDOWN_BOARD = 3,           /* the board reports a fault (bridge_board_fault) */
};

/* What the board tells the core at start-up: its converters' widths, the default watchdog. */
struct bridge_params {
    enum bridge_transport transport;
    uint32_t watchdog_us;   /* until a CONFIG sets it (hardware_watchdog_ms) */
    uint8_t dac_bits;       /* valve D/A codes: null is 2^(dac_bits-1) */
    uint8_t length_bits;    /* a length code at 0 or 2^bits - 1 is at a rail */
    uint8_t pressure_bits;
};

struct bridge {
    struct bridge_params p;
    uint16_t null_code, length_top, pressure_top;
    uint8_t version;              /* the protocol version spoken: BP_VERSION_MIN until a CONFIG */
    /* outputs */
    bool enabled;                 /* the amplifier enable as last written */
    uint16_t codes[BP_VALVES];    /* the D/A codes as last written */
    bool pump_run, dump_closed;   /* v2: the power unit's outputs as last written (off: dump open) */
    /* watchdog */
    bool armed, tripped, faulted; /* faulted: BRIDGE_FAULT (version refused, board fault) */
    uint32_t last_cmd_us;
    /* heartbeat and counters */
    uint32_t next_status_us;
    uint32_t commands, watchdog_trips, frame_errors, status_sent;
    uint16_t last_cmd_seq;
    /* decoders */
    struct bp_can_asm can_asm;
    struct bp_deframer deframer;
};

void bridge_init(struct bridge *b, const struct bridge_params *p, uint32_t now_us);
/* One CAN frame from the bus. err: an error frame; ext: an extended identifier. */
void bridge_can_rx(struct bridge *b, uint32_t id, bool ext, bool err, const uint8_t *data, uint8_t len,
                   uint32_t now_us);
/* Bytes from the serial line. */
void bridge_serial_rx(struct bridge *b, const uint8_t *data, uint32_t n, uint32_t now_us);
/* Timers: the watchdog and the heartbeat. Call after draining the input, and by the deadline. */
void bridge_tick(struct bridge *b, uint32_t now_us);
/* Microseconds from now until bridge_tick must run next. */
uint32_t bridge_next_deadline_us(const struct bridge *b, uint32_t now_us);
/* The board reports a fault of its own (a converter not answering, ...): shut down, BRIDGE_FAULT. */
void bridge_board_fault(struct bridge *b);
/* The one shutdown path: the outputs first (amplifier enable off; under v2 the pump off and the dump
 * valve de-energised, i.e. open), then the D/A codes to null. */
void bridge_shutdown(struct bridge *b, enum shutdown_reason why);
/* The status flags now (without the sample's sensor fault). */
uint8_t bridge_flags(const struct bridge *b);

#endif
