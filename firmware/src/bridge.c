#include "bridge.h"

#include <string.h>

#define STATUS_PERIOD_US (BP_STATUS_PERIOD_MS * 1000u)
#define WATCHDOG_SLACK_US 100u   /* wake this long after the deadline so that "more than" holds */

static bool due(uint32_t now, uint32_t t) { return (int32_t)(now - t) >= 0; }

/* v2: the power unit's outputs (only once a host has configured v2: before, they are not the bridge's) */
static void power_set(struct bridge *b, bool pump_run, bool dump_closed)
{
    if (b->version < 2 || (pump_run == b->pump_run && dump_closed == b->dump_closed))
        return;
    board_power_outputs(pump_run, dump_closed);
    b->pump_run = pump_run;
    b->dump_closed = dump_closed;
}

static void null_codes(struct bridge *b)
{
    for (unsigned k = 0; k < BP_VALVES; k++)
        b->codes[k] = b->null_code;
    board_dac_write(b->codes);
}

static void outputs_off(struct bridge *b)
{
    board_amp_enable(false);      /* first: a disabled amplifier drives no coil, whatever the D/A says */
    b->enabled = false;
    power_set(b, false, false);   /* the pump off, the dump valve open: the accumulators discharge */
    null_codes(b);
}

void bridge_shutdown(struct bridge *b, enum shutdown_reason why)
{
    outputs_off(b);
    board_event(EV_SHUTDOWN, (uint32_t)why, 0);
}

void bridge_init(struct bridge *b, const struct bridge_params *p, uint32_t now_us)
{
    memset(b, 0, sizeof *b);
    b->p = *p;
    b->version = BP_VERSION_MIN;
    b->null_code = (uint16_t)(1u << (p->dac_bits - 1));
    b->length_top = (uint16_t)((1u << p->length_bits) - 1u);
    b->pressure_top = (uint16_t)((1u << p->pressure_bits) - 1u);
    b->next_status_us = now_us;
    bp_can_asm_init(&b->can_asm);
    bp_deframer_init(&b->deframer);
    outputs_off(b);
}

uint8_t bridge_flags(const struct bridge *b)
{
    uint32_t in = board_inputs();
    uint8_t f = 0;
    if (b->enabled)
        f |= BP_FLAG_VALVES_ENABLED;
    if (b->tripped)
        f |= BP_FLAG_BRIDGE_WATCHDOG;
    if (b->faulted)
        f |= BP_FLAG_BRIDGE_FAULT;
    if (in & BOARD_IN_SUPPLY_LOW)
        f |= BP_FLAG_SUPPLY_LOW;
    if (in & BOARD_IN_ESTOP)
        f |= BP_FLAG_ESTOP;
    return f;
}

static void send_status(struct bridge *b)
{
    struct bp_status st = {
        .counter = (uint16_t)++b->status_sent,
        .flags = bridge_flags(b),
        .commands_received = (uint16_t)b->commands,
        .frame_errors = (uint16_t)b->frame_errors,
        .watchdog_trips = (uint16_t)b->watchdog_trips,
        .last_cmd_seq = b->last_cmd_seq,
        .watchdog_ms_x10 = (uint16_t)((b->p.watchdog_us + 50u) / 100u),
        .version = b->version,
    };
    if (b->p.transport == BRIDGE_SERIAL) {
        uint8_t out[BP_SERIAL_OUT_MAX];
        if (board_serial_send(out, (uint16_t)bp_serial_encode_status(&st, out)))
            b->frame_errors++;
    } else {
        struct bp_can_frame f;
        bp_can_encode_status(&st, &f);
        if (board_can_send(f.id, f.data, f.len, false))
            b->frame_errors++;
    }
}

static void send_config_ack(struct bridge *b, bool refused)
{
    struct bp_can_frame f;
    bp_can_encode_config_ack((uint16_t)((b->p.watchdog_us + 50u) / 100u), b->version, refused, &f);
    if (board_can_send(f.id, f.data, f.len, false))
        b->frame_errors++;
}

/* v2: the power byte: the inputs (set when healthy) and the outputs as driven */
static uint8_t power_byte(const struct bridge *b)
{
    static const struct {
        uint32_t in;
        uint8_t bit;
    } map[] = {{BOARD_IN_GATE_CLOSED, BP_POWER_GATE_CLOSED}, {BOARD_IN_RUN_KEY, BP_POWER_RUN_KEY},
               {BOARD_IN_PUMP_RUNNING, BP_POWER_PUMP_RUNNING}, {BOARD_IN_FILTER_OK, BP_POWER_FILTER_OK},
               {BOARD_IN_OIL_TEMP_OK, BP_POWER_OIL_TEMP_OK}};
    uint32_t in = board_inputs();
    uint32_t p = (in & BOARD_IN_ESTOP) ? 0u : BP_POWER_ESTOP_LOOP_CLOSED;
    for (unsigned i = 0; i < sizeof map / sizeof map[0]; i++)
        if (in & map[i].in)
            p |= map[i].bit;
    if (b->pump_run)
        p |= BP_POWER_OUT_PUMP_RUN;
    if (b->dump_closed)
        p |= BP_POWER_OUT_DUMP_CLOSED;
    return (uint8_t)p;
}

static void reply(struct bridge *b, uint16_t seq)
{
    struct board_sample s;
    struct bp_feedback fb;
    uint8_t rail = 0;
    board_adc_sample(&s);
    for (unsigned k = 0; k < BP_VALVES; k++) {
        fb.length[k] = s.length[k];
        fb.pressure[k] = s.pressure[k];
        if (s.length[k] == 0 || s.length[k] >= b->length_top || s.pressure[k] == 0 ||
            s.pressure[k] >= b->pressure_top)
            rail = BP_FLAG_SENSOR_FAULT;   /* an input at a rail: open, shorted or out of range */
    }
    fb.seq = seq;
    fb.flags = (uint8_t)(bridge_flags(b) | rail);
    fb.version = b->version;
    fb.power = b->version >= 2 ? power_byte(b) : 0;
    fb.supply = s.supply;
    fb.oil_temperature = s.oil_temperature;
    if (b->p.transport == BRIDGE_SERIAL) {
        uint8_t out[BP_SERIAL_OUT_MAX];
        if (board_serial_send(out, (uint16_t)bp_serial_encode_feedback(&fb, out)))
            b->frame_errors++;
    } else {
        struct bp_can_frame f[3];
        unsigned n = bp_can_encode_feedback(&fb, b->p.transport == BRIDGE_CAN_FD, f);
        for (unsigned i = 0; i < n; i++)
            if (board_can_send(f[i].id, f[i].data, f[i].len, f[i].fd))
                b->frame_errors++;
    }
}

static void on_command(struct bridge *b, const struct bp_msg *m, uint32_t now)
{
    if ((m->pump_run || m->dump_close) && b->version < 2) {
        /* a field this version reserves: an invalid frame, as a reserved bit set is */
        b->frame_errors++;
        board_event(EV_COMMAND_REFUSED, m->seq, b->version);
        return;
    }
    b->last_cmd_us = now;
    b->commands++;
    b->last_cmd_seq = m->seq;
    if (!m->enable && !m->pump_run && !m->dump_close) {
        if (b->tripped)
            board_event(EV_REARMED, 0, 0);
        b->tripped = false;       /* the host has seen the fault, every output off: re-armed */
        b->armed = false;
    } else if (!b->tripped) {
        b->armed = true;          /* an output is energised: the watchdog guards it */
    }
    bool ok = !b->tripped && !b->faulted;
    if (m->enable && ok) {
        memcpy(b->codes, m->code, sizeof b->codes);
        board_dac_write(b->codes);
        board_amp_enable(true);   /* after the codes: the coil sees the commanded current at once */
        b->enabled = true;
    } else if (b->enabled) {
        board_amp_enable(false);
        b->enabled = false;
        null_codes(b);
    }
    power_set(b, m->pump_run && ok, m->dump_close && ok);
    reply(b, m->seq);
}

static void on_config(struct bridge *b, const struct bp_msg *m)
{
    bool refused = m->version < BP_VERSION_MIN || m->version > BP_VERSION;
    if (refused) {
        board_event(EV_CONFIG_REFUSED, m->version, BP_VERSION);
        b->faulted = true;
        bridge_shutdown(b, SHUTDOWN_VERSION_REFUSED);
    } else {
        if (m->version < 2)
            power_set(b, false, false);   /* a version without them cannot hold them */
        bool take_over = m->version >= 2 && b->version < 2;
        b->version = m->version;
        if (take_over)                    /* from now on the power unit's outputs are the bridge's */
            board_power_outputs(b->pump_run, b->dump_closed);
        b->p.watchdog_us = (uint32_t)m->watchdog_ms_x10 * 100u;
        b->faulted = false;
        board_event(EV_CONFIG, b->p.watchdog_us, b->version);
    }
    send_status(b);
    if (b->p.transport != BRIDGE_SERIAL)
        send_config_ack(b, refused);      /* CAN's STATUS has no room for the version */
}

static void dispatch(struct bridge *b, enum bp_result r, const struct bp_msg *m, uint32_t now)
{
    if (r == BP_IGNORED)
        return;
    if (r != BP_OK) {
        b->frame_errors++;
        return;
    }
    if (m->kind == BP_COMMAND)
        on_command(b, m, now);
    else if (m->kind == BP_CONFIG)
        on_config(b, m);
}

void bridge_can_rx(struct bridge *b, uint32_t id, bool ext, bool err, const uint8_t *data, uint8_t len,
                   uint32_t now_us)
{
    struct bp_msg m;
    if (err) {
        b->frame_errors++;
        return;
    }
    if (ext || bp_can_is_bridge_id(id))
        return;                   /* other nodes' frames, or bridge frames */
    dispatch(b, bp_can_decode_host(&b->can_asm, id, data, len, &m), &m, now_us);
}

void bridge_serial_rx(struct bridge *b, const uint8_t *data, uint32_t n, uint32_t now_us)
{
    struct bp_msg m;
    for (uint32_t i = 0; i < n; i++)
        dispatch(b, bp_deframe_byte(&b->deframer, data[i], &m), &m, now_us);
}

void bridge_tick(struct bridge *b, uint32_t now_us)
{
    if (b->armed && !b->tripped && now_us - b->last_cmd_us > b->p.watchdog_us) {
        b->tripped = true;
        b->watchdog_trips++;
        bridge_shutdown(b, SHUTDOWN_WATCHDOG);
        board_event(EV_WATCHDOG_TRIP, now_us - b->last_cmd_us, b->p.watchdog_us);
    }
    if (due(now_us, b->next_status_us)) {
        b->next_status_us += STATUS_PERIOD_US;
        if (due(now_us, b->next_status_us))
            b->next_status_us = now_us + STATUS_PERIOD_US;   /* fell behind: no burst of heartbeats */
        send_status(b);
    }
}

uint32_t bridge_next_deadline_us(const struct bridge *b, uint32_t now_us)
{
    uint32_t dt = due(now_us, b->next_status_us) ? 0 : b->next_status_us - now_us;
    if (b->armed && !b->tripped) {
        uint32_t t = b->last_cmd_us + b->p.watchdog_us + WATCHDOG_SLACK_US;
        uint32_t w = due(now_us, t) ? 0 : t - now_us;
        if (w < dt)
            dt = w;
    }
    return dt;
}

void bridge_board_fault(struct bridge *b)
{
    b->faulted = true;
    bridge_shutdown(b, SHUTDOWN_BOARD);
}
