#include "proto.h"

#include <string.h>

#include "wire.h"

#define MASK(w) (((uint64_t)1 << (w)) - 1u)

/* ---- CAN ---- */
void bp_can_asm_init(struct bp_can_asm *a)
{
    memset(a, 0, sizeof *a);
    a->pending = -1;
    a->done = -1;
}

bool bp_can_is_bridge_id(uint32_t id)
{
    return id == BP_CAN_FB_P012_ID || id == BP_CAN_FB_P345_ID || id == BP_CAN_FB_L345_ID || id == BP_CAN_FB_L012_ID ||
           id == BP_CAN_FB_FD_ID || id == BP_CAN_STATUS_ID || id == BP_CAN_FB_POWER_ID || id == BP_CAN_CONFIG_ACK_ID;
}

static void asm_open(struct bp_can_asm *a, int seq)
{
    if (a->pending >= 0 && a->pending != seq)
        a->incomplete++;
    a->pending = seq;
}

static bool asm_close(struct bp_can_asm *a, int seq)
{
    if (a->pending == seq) {
        a->pending = -1;
        a->done = seq;
        return true;
    }
    if (seq == a->done) {
        a->duplicates++;
    } else {
        a->incomplete++;
        a->pending = -1;
    }
    return false;
}

static void unpack_codes(const uint8_t *d, unsigned off, unsigned w, unsigned n, uint16_t *dst)
{
    for (unsigned k = 0; k < n; k++)
        dst[k] = (uint16_t)get_bits(d, off + k * w, w);
}

enum bp_result bp_can_decode_host(struct bp_can_asm *a, uint32_t id, const uint8_t *d, uint8_t len,
                                  struct bp_msg *out)
{
    out->kind = BP_NONE;
    switch (id) {
    case BP_CAN_CONFIG_ID:
        if (len != BP_CAN_CONFIG_LEN)
            return BP_E_LENGTH;
        if (get_bits(d, BP_CAN_CONFIG_RESERVED_OFF, BP_CAN_CONFIG_RESERVED_W))
            return BP_E_VALUE;
        out->kind = BP_CONFIG;
        out->watchdog_ms_x10 = (uint16_t)get_bits(d, BP_CAN_CONFIG_WATCHDOG_MS_X10_OFF, BP_CAN_CONFIG_WATCHDOG_MS_X10_W);
        out->version = (uint8_t)get_bits(d, BP_CAN_CONFIG_VERSION_OFF, BP_CAN_CONFIG_VERSION_W);
        return BP_OK;
    case BP_CAN_CMD_FD_ID:
        if (len != BP_CAN_CMD_FD_LEN)
            return BP_E_LENGTH;
        if (get_bits(d, BP_CAN_CMD_FD_RESERVED_OFF, BP_CAN_CMD_FD_RESERVED_W) ||
            get_bits(d, BP_CAN_CMD_FD_RESERVED_TAIL_OFF, BP_CAN_CMD_FD_RESERVED_TAIL_W))
            return BP_E_VALUE;
        unpack_codes(d, BP_CAN_CMD_FD_CODE_OFF, BP_CAN_CMD_FD_CODE_W, BP_CAN_CMD_FD_CODE_N,
                     &out->code[BP_CAN_CMD_FD_CODE_FIRST]);
        out->seq = (uint16_t)get_bits(d, BP_CAN_CMD_FD_SEQ_OFF, BP_CAN_CMD_FD_SEQ_W);
        out->enable = get_bits(d, BP_CAN_CMD_FD_ENABLE_OFF, BP_CAN_CMD_FD_ENABLE_W) != 0;
        out->pump_run = get_bits(d, BP_CAN_CMD_FD_PUMP_RUN_OFF, BP_CAN_CMD_FD_PUMP_RUN_W) != 0;
        out->dump_close = get_bits(d, BP_CAN_CMD_FD_DUMP_CLOSE_OFF, BP_CAN_CMD_FD_DUMP_CLOSE_W) != 0;
        out->kind = BP_COMMAND;
        return BP_OK;
    case BP_CAN_CMD_V345_ID: {
        if (len != BP_CAN_CMD_V345_LEN)
            return BP_E_LENGTH;
        if (get_bits(d, BP_CAN_CMD_V345_RESERVED_OFF, BP_CAN_CMD_V345_RESERVED_W))
            return BP_E_VALUE;
        asm_open(a, (int)get_bits(d, BP_CAN_CMD_V345_SEQ_OFF, BP_CAN_CMD_V345_SEQ_W));
        unpack_codes(d, BP_CAN_CMD_V345_CODE_OFF, BP_CAN_CMD_V345_CODE_W, BP_CAN_CMD_V345_CODE_N,
                     &a->part[BP_CAN_CMD_V345_CODE_FIRST]);
        return BP_OK;
    }
    case BP_CAN_CMD_V012_ID: {
        if (len != BP_CAN_CMD_V012_LEN)
            return BP_E_LENGTH;
        if (get_bits(d, BP_CAN_CMD_V012_RESERVED_OFF, BP_CAN_CMD_V012_RESERVED_W))
            return BP_E_VALUE;
        int seq = (int)get_bits(d, BP_CAN_CMD_V012_SEQ_OFF, BP_CAN_CMD_V012_SEQ_W);
        if (!asm_close(a, seq))
            return BP_OK;
        unpack_codes(d, BP_CAN_CMD_V012_CODE_OFF, BP_CAN_CMD_V012_CODE_W, BP_CAN_CMD_V012_CODE_N,
                     &a->part[BP_CAN_CMD_V012_CODE_FIRST]);
        memcpy(out->code, a->part, sizeof out->code);
        out->seq = (uint16_t)seq;
        out->enable = get_bits(d, BP_CAN_CMD_V012_ENABLE_OFF, BP_CAN_CMD_V012_ENABLE_W) != 0;
        out->pump_run = get_bits(d, BP_CAN_CMD_V012_PUMP_RUN_OFF, BP_CAN_CMD_V012_PUMP_RUN_W) != 0;
        out->dump_close = get_bits(d, BP_CAN_CMD_V012_DUMP_CLOSE_OFF, BP_CAN_CMD_V012_DUMP_CLOSE_W) != 0;
        out->kind = BP_COMMAND;
        return BP_OK;
    }
    default:
        return BP_E_ID;
    }
}

static void frame_init(struct bp_can_frame *f, uint32_t id, uint8_t len)
{
    memset(f, 0, sizeof *f);
    f->id = id;
    f->len = len;
    f->fd = len > 8;
}

static void pack_codes(uint8_t *d, unsigned off, unsigned w, unsigned n, const uint16_t *src)
{
    for (unsigned k = 0; k < n; k++)
        put_bits(d, off + k * w, w, src[k] & MASK(w));
}

unsigned bp_can_encode_feedback(const struct bp_feedback *fb, bool fd, struct bp_can_frame out[3])
{
    if (fd) {
        struct bp_can_frame *f = &out[0];
        frame_init(f, BP_CAN_FB_FD_ID, BP_CAN_FB_FD_LEN);
        put_bits(f->data, BP_CAN_FB_FD_SEQ_OFF, BP_CAN_FB_FD_SEQ_W, fb->seq & MASK(BP_CAN_FB_FD_SEQ_W));
        put_bits(f->data, BP_CAN_FB_FD_FLAGS_OFF, BP_CAN_FB_FD_FLAGS_W, fb->flags);
        pack_codes(f->data, BP_CAN_FB_FD_LENGTH_OFF, BP_CAN_FB_FD_LENGTH_W, BP_CAN_FB_FD_LENGTH_N,
                   &fb->length[BP_CAN_FB_FD_LENGTH_FIRST]);
        pack_codes(f->data, BP_CAN_FB_FD_PRESSURE_OFF, BP_CAN_FB_FD_PRESSURE_W, BP_CAN_FB_FD_PRESSURE_N,
                   &fb->pressure[BP_CAN_FB_FD_PRESSURE_FIRST]);
        if (fb->version >= BP_CAN_FB_FD_POWER_SINCE) {
            put_bits(f->data, BP_CAN_FB_FD_POWER_OFF, BP_CAN_FB_FD_POWER_W, fb->power);
            put_bits(f->data, BP_CAN_FB_FD_SUPPLY_PRESSURE_OFF, BP_CAN_FB_FD_SUPPLY_PRESSURE_W, fb->supply);
            put_bits(f->data, BP_CAN_FB_FD_OIL_TEMPERATURE_OFF, BP_CAN_FB_FD_OIL_TEMPERATURE_W, fb->oil_temperature);
        }
        return 1;
    }
    unsigned n = 0;
    if (fb->version >= BP_CAN_FB_POWER_SINCE && (fb->seq & 1u)) {   /* odd seq: no pressure frame, the power one */
        struct bp_can_frame *f = &out[n++];
        frame_init(f, BP_CAN_FB_POWER_ID, BP_CAN_FB_POWER_LEN);
        put_bits(f->data, BP_CAN_FB_POWER_SEQ_OFF, BP_CAN_FB_POWER_SEQ_W, fb->seq & MASK(BP_CAN_FB_POWER_SEQ_W));
        put_bits(f->data, BP_CAN_FB_POWER_POWER_OFF, BP_CAN_FB_POWER_POWER_W, fb->power);
        put_bits(f->data, BP_CAN_FB_POWER_SUPPLY_PRESSURE_OFF, BP_CAN_FB_POWER_SUPPLY_PRESSURE_W, fb->supply);
        put_bits(f->data, BP_CAN_FB_POWER_OIL_TEMPERATURE_OFF, BP_CAN_FB_POWER_OIL_TEMPERATURE_W, fb->oil_temperature);
    }
    unsigned r = fb->seq & 3u;   /* which pressure group follows this seq (see pressure_group()) */
    if (r == 0 || r == 2) {
        struct bp_can_frame *f = &out[n++];
        if (r == 0) {
            frame_init(f, BP_CAN_FB_P012_ID, BP_CAN_FB_P012_LEN);
            put_bits(f->data, BP_CAN_FB_P012_SEQ_OFF, BP_CAN_FB_P012_SEQ_W, fb->seq & MASK(BP_CAN_FB_P012_SEQ_W));
            pack_codes(f->data, BP_CAN_FB_P012_PRESSURE_OFF, BP_CAN_FB_P012_PRESSURE_W, BP_CAN_FB_P012_PRESSURE_N,
                       &fb->pressure[BP_CAN_FB_P012_PRESSURE_FIRST]);
        } else {
            frame_init(f, BP_CAN_FB_P345_ID, BP_CAN_FB_P345_LEN);
            put_bits(f->data, BP_CAN_FB_P345_SEQ_OFF, BP_CAN_FB_P345_SEQ_W, fb->seq & MASK(BP_CAN_FB_P345_SEQ_W));
            pack_codes(f->data, BP_CAN_FB_P345_PRESSURE_OFF, BP_CAN_FB_P345_PRESSURE_W, BP_CAN_FB_P345_PRESSURE_N,
                       &fb->pressure[BP_CAN_FB_P345_PRESSURE_FIRST]);
        }
    }
    struct bp_can_frame *f = &out[n++];
    frame_init(f, BP_CAN_FB_L345_ID, BP_CAN_FB_L345_LEN);
    put_bits(f->data, BP_CAN_FB_L345_SEQ_OFF, BP_CAN_FB_L345_SEQ_W, fb->seq & MASK(BP_CAN_FB_L345_SEQ_W));
    pack_codes(f->data, BP_CAN_FB_L345_LENGTH_OFF, BP_CAN_FB_L345_LENGTH_W, BP_CAN_FB_L345_LENGTH_N,
               &fb->length[BP_CAN_FB_L345_LENGTH_FIRST]);
    f = &out[n++];
    frame_init(f, BP_CAN_FB_L012_ID, BP_CAN_FB_L012_LEN);
    put_bits(f->data, BP_CAN_FB_L012_SEQ_OFF, BP_CAN_FB_L012_SEQ_W, fb->seq & MASK(BP_CAN_FB_L012_SEQ_W));
    put_bits(f->data, BP_CAN_FB_L012_FLAGS_OFF, BP_CAN_FB_L012_FLAGS_W, fb->flags);
    pack_codes(f->data, BP_CAN_FB_L012_LENGTH_OFF, BP_CAN_FB_L012_LENGTH_W, BP_CAN_FB_L012_LENGTH_N,
               &fb->length[BP_CAN_FB_L012_LENGTH_FIRST]);
    return n;
}

void bp_can_encode_status(const struct bp_status *st, struct bp_can_frame *f)
{
    frame_init(f, BP_CAN_STATUS_ID, BP_CAN_STATUS_LEN);
#define PUT(field, v) put_bits(f->data, BP_CAN_STATUS_##field##_OFF, BP_CAN_STATUS_##field##_W, \
                               (v) & MASK(BP_CAN_STATUS_##field##_W))
    PUT(COUNTER, st->counter);
    PUT(FLAGS, st->flags);
    PUT(COMMANDS_RECEIVED, st->commands_received);
    PUT(FRAME_ERRORS, st->frame_errors);
    PUT(WATCHDOG_TRIPS, st->watchdog_trips);
    PUT(LAST_CMD_SEQ, st->last_cmd_seq);
    PUT(WATCHDOG_MS_X10, st->watchdog_ms_x10);
#undef PUT
}

void bp_can_encode_config_ack(uint16_t watchdog_ms_x10, uint8_t version, bool refused, struct bp_can_frame *f)
{
    frame_init(f, BP_CAN_CONFIG_ACK_ID, BP_CAN_CONFIG_ACK_LEN);
    put_bits(f->data, BP_CAN_CONFIG_ACK_WATCHDOG_MS_X10_OFF, BP_CAN_CONFIG_ACK_WATCHDOG_MS_X10_W, watchdog_ms_x10);
    put_bits(f->data, BP_CAN_CONFIG_ACK_VERSION_OFF, BP_CAN_CONFIG_ACK_VERSION_W, version);
    put_bits(f->data, BP_CAN_CONFIG_ACK_REFUSED_OFF, BP_CAN_CONFIG_ACK_REFUSED_W, refused ? 1u : 0u);
}

/* ---- serial ---- */
void bp_deframer_init(struct bp_deframer *d)
{
    memset(d, 0, sizeof *d);
}

enum bp_result bp_deframe_byte(struct bp_deframer *d, uint8_t byte, struct bp_msg *out)
{
    out->kind = BP_NONE;
    if (byte != 0) {
        if (d->skipping)
            return BP_OK;
        if (d->len == BP_SERIAL_MAX_FRAME) {   /* no delimiter within a frame's length: garbage */
            d->len = 0;
            d->skipping = true;
            return BP_E_FRAMING;
        }
        d->buf[d->len++] = byte;
        return BP_OK;
    }
    if (d->skipping) {                          /* resynchronised at this delimiter */
        d->skipping = false;
        return BP_OK;
    }
    if (d->len == 0)
        return BP_OK;
    enum bp_result r = bp_serial_decode(d->buf, d->len, out);
    d->len = 0;
    return r;
}

static size_t serial_size(uint8_t type)
{
    switch (type) {
    case BP_SER_COMMAND_TYPE: return BP_SER_COMMAND_SIZE;
    case BP_SER_FEEDBACK_TYPE: return BP_SER_FEEDBACK_SIZE;
    case BP_SER_STATUS_TYPE: return BP_SER_STATUS_SIZE;
    case BP_SER_CONFIG_TYPE: return BP_SER_CONFIG_SIZE;
    case BP_SER_FEEDBACK_V2_TYPE: return BP_SER_FEEDBACK_V2_SIZE;
    default: return 0;
    }
}

enum bp_result bp_serial_decode(const uint8_t *frame, size_t n, struct bp_msg *out)
{
    uint8_t raw[BP_SERIAL_MAX_FRAME];
    out->kind = BP_NONE;
    if (n > BP_SERIAL_MAX_FRAME)
        return BP_E_FRAMING;
    int m = cobs_decode(frame, n, raw);
    if (m < 0)
        return BP_E_FRAMING;
    if (m < 3)
        return BP_E_LENGTH;
    size_t body = (size_t)m - 2;
    if (crc16_ccitt(raw, body, 0xFFFF) != (uint16_t)((raw[body] << 8) | raw[body + 1]))
        return BP_E_CRC;
    size_t want = serial_size(raw[0]);
    if (want == 0)
        return BP_E_ID;
    if (body != want)
        return BP_E_LENGTH;
    if (raw[0] == BP_SER_CONFIG_TYPE) {
        out->kind = BP_CONFIG;
        out->watchdog_ms_x10 = get_u16(&raw[BP_SER_CONFIG_WATCHDOG_MS_X10_OFF]);
        out->version = raw[BP_SER_CONFIG_VERSION_OFF];
        return BP_OK;
    }
    if (raw[0] != BP_SER_COMMAND_TYPE)
        return BP_IGNORED;
    uint8_t flags = raw[BP_SER_COMMAND_FLAGS_OFF];
    if (flags & (uint8_t)~(BP_CMD_ENABLE | BP_CMD_PUMP_RUN | BP_CMD_DUMP_CLOSE))
        return BP_E_VALUE;
    for (unsigned k = 0; k < BP_SER_COMMAND_CODE_N; k++) {
        uint16_t c = get_u16(&raw[BP_SER_COMMAND_CODE_OFF + BP_SER_COMMAND_CODE_W * k]);
        if (c > MASK(BP_DAC_BITS))
            return BP_E_VALUE;
        out->code[k] = c;
    }
    out->seq = get_u16(&raw[BP_SER_COMMAND_SEQ_OFF]);
    out->enable = (flags & BP_CMD_ENABLE) != 0;
    out->pump_run = (flags & BP_CMD_PUMP_RUN) != 0;
    out->dump_close = (flags & BP_CMD_DUMP_CLOSE) != 0;
    out->kind = BP_COMMAND;
    return BP_OK;
}

static size_t seal(uint8_t *body, size_t n, uint8_t *out)
{
    uint16_t crc = crc16_ccitt(body, n, 0xFFFF);
    body[n] = (uint8_t)(crc >> 8);
    body[n + 1] = (uint8_t)crc;
    size_t m = cobs_encode(body, n + 2, out);
    out[m] = 0;
    return m + 1;
}

size_t bp_serial_encode_feedback(const struct bp_feedback *fb, uint8_t *out)
{
    uint8_t b[BP_SER_FEEDBACK_V2_SIZE + 2];
    if (fb->version >= BP_SER_FEEDBACK_V2_SINCE) {
        b[0] = BP_SER_FEEDBACK_V2_TYPE;
        put_u16(&b[BP_SER_FEEDBACK_V2_SEQ_OFF], fb->seq);
        b[BP_SER_FEEDBACK_V2_FLAGS_OFF] = fb->flags;
        for (unsigned k = 0; k < BP_VALVES; k++) {
            put_u16(&b[BP_SER_FEEDBACK_V2_LENGTH_OFF + BP_SER_FEEDBACK_V2_LENGTH_W * k], fb->length[k]);
            put_u16(&b[BP_SER_FEEDBACK_V2_PRESSURE_OFF + BP_SER_FEEDBACK_V2_PRESSURE_W * k], fb->pressure[k]);
        }
        b[BP_SER_FEEDBACK_V2_POWER_OFF] = fb->power;
        put_u16(&b[BP_SER_FEEDBACK_V2_SUPPLY_PRESSURE_OFF], fb->supply);
        put_u16(&b[BP_SER_FEEDBACK_V2_OIL_TEMPERATURE_OFF], fb->oil_temperature);
        return seal(b, BP_SER_FEEDBACK_V2_SIZE, out);
    }
    b[0] = BP_SER_FEEDBACK_TYPE;
    put_u16(&b[BP_SER_FEEDBACK_SEQ_OFF], fb->seq);
    b[BP_SER_FEEDBACK_FLAGS_OFF] = fb->flags;
    for (unsigned k = 0; k < BP_VALVES; k++) {
        put_u16(&b[BP_SER_FEEDBACK_LENGTH_OFF + BP_SER_FEEDBACK_LENGTH_W * k], fb->length[k]);
        put_u16(&b[BP_SER_FEEDBACK_PRESSURE_OFF + BP_SER_FEEDBACK_PRESSURE_W * k], fb->pressure[k]);
    }
    return seal(b, BP_SER_FEEDBACK_SIZE, out);
}

size_t bp_serial_encode_status(const struct bp_status *st, uint8_t *out)
{
    uint8_t b[BP_SER_STATUS_SIZE + 2];
    b[0] = BP_SER_STATUS_TYPE;
    put_u16(&b[BP_SER_STATUS_COUNTER_OFF], st->counter);
    b[BP_SER_STATUS_FLAGS_OFF] = st->flags;
    put_u16(&b[BP_SER_STATUS_COMMANDS_RECEIVED_OFF], st->commands_received);
    put_u16(&b[BP_SER_STATUS_FRAME_ERRORS_OFF], st->frame_errors);
    put_u16(&b[BP_SER_STATUS_WATCHDOG_TRIPS_OFF], st->watchdog_trips);
    put_u16(&b[BP_SER_STATUS_LAST_CMD_SEQ_OFF], st->last_cmd_seq);
    put_u16(&b[BP_SER_STATUS_WATCHDOG_MS_X10_OFF], st->watchdog_ms_x10);
    b[BP_SER_STATUS_VERSION_OFF] = st->version;
    return seal(b, BP_SER_STATUS_SIZE, out);
}
