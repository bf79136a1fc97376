/* Protocol v1 and v2 codecs (docs/bridge-protocol.md), laid out by bridge_proto.h (generated from
 * drivers/bridge_spec.py). The bridge side only: decode host frames, encode bridge frames. Every
 * function does bounded work: at most one frame of BP_SERIAL_MAX_FRAME or 32 bytes. */
#ifndef PROTO_H
#define PROTO_H

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

#include "bridge_proto.h"

/* What a received frame came to; the error kinds are those the host counts (drivers/wire.py). */
enum bp_result {
    BP_OK = 0,      /* decoded; see bp_msg.kind */
    BP_E_CRC,
    BP_E_FRAMING,
    BP_E_LENGTH,
    BP_E_ID,
    BP_E_VALUE,
    BP_IGNORED,     /* a valid frame not meant for the bridge (its own kind, looped back) */
};

enum bp_kind { BP_NONE = 0, BP_COMMAND, BP_CONFIG };

struct bp_msg {
    enum bp_kind kind;
    uint16_t seq;             /* command: 8 bits on CAN, 16 on serial */
    bool enable;
    bool pump_run, dump_close; /* v2 outputs (decoded whatever the version: the bridge judges them) */
    uint16_t code[BP_VALVES]; /* valve D/A codes, BP_DAC_BITS wide */
    uint16_t watchdog_ms_x10; /* config */
    uint8_t version;          /* config */
};

struct bp_feedback {
    uint16_t seq;
    uint8_t flags;
    uint16_t length[BP_VALVES];
    uint16_t pressure[BP_VALVES];
    uint8_t version;              /* 2: the power unit's fields below are sent */
    uint8_t power;                /* BP_POWER_* bits */
    uint16_t supply, oil_temperature;
};

struct bp_status {
    uint16_t counter, commands_received, frame_errors, watchdog_trips, last_cmd_seq, watchdog_ms_x10;
    uint8_t flags, version;
};

/* ---- CAN ---- */
#define BP_CAN_MAX_DATA 32u
struct bp_can_frame {
    uint32_t id;
    uint8_t len;
    bool fd;
    uint8_t data[BP_CAN_MAX_DATA];
};

/* The command set assembler: CMD_V345 opens a set, CMD_V012 with the same seq closes it. */
struct bp_can_asm {
    int pending, done;            /* seq, or -1 */
    uint32_t incomplete, duplicates;
    uint16_t part[BP_VALVES];
};

void bp_can_asm_init(struct bp_can_asm *a);
/* True if id is a frame the bridge sends (looped back, or another bridge's): not for the bridge. */
bool bp_can_is_bridge_id(uint32_t id);
/* One host frame (standard id, not an error frame). BP_OK with out->kind BP_NONE when it
 * completed nothing. */
enum bp_result bp_can_decode_host(struct bp_can_asm *a, uint32_t id, const uint8_t *data, uint8_t len,
                                  struct bp_msg *out);
/* The frames of one feedback set in send order; returns their number (1 to 3). */
unsigned bp_can_encode_feedback(const struct bp_feedback *fb, bool fd, struct bp_can_frame out[3]);
void bp_can_encode_status(const struct bp_status *st, struct bp_can_frame *out);
/* v2: the answer to a CONFIG, the version spoken from now on. */
void bp_can_encode_config_ack(uint16_t watchdog_ms_x10, uint8_t version, bool refused, struct bp_can_frame *out);

/* ---- serial ---- */
/* Longest encoded message with its delimiter (FEEDBACK_V2: 35 bytes, one COBS code byte, 0x00). */
#define BP_SERIAL_OUT_MAX 40u

struct bp_deframer {
    uint8_t buf[BP_SERIAL_MAX_FRAME];
    uint8_t len;
    bool skipping;
};

void bp_deframer_init(struct bp_deframer *d);
/* One received byte. BP_OK with out->kind BP_NONE while no frame is complete. */
enum bp_result bp_deframe_byte(struct bp_deframer *d, uint8_t byte, struct bp_msg *out);
/* One COBS frame without its delimiter. */
enum bp_result bp_serial_decode(const uint8_t *frame, size_t n, struct bp_msg *out);
/* Encoded message with its delimiter into out (BP_SERIAL_OUT_MAX); returns the length. */
size_t bp_serial_encode_feedback(const struct bp_feedback *fb, uint8_t *out);
size_t bp_serial_encode_status(const struct bp_status *st, uint8_t *out);

#endif
