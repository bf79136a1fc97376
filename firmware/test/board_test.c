#include "board_test.h"

#include <string.h>

char tb_ops[TB_MAX_OPS + 1];
unsigned tb_n_ops;
uint16_t tb_dac[BP_VALVES];
int tb_amp = -1;
int tb_pump = -1, tb_dump = -1;
struct bp_can_frame tb_frames[TB_MAX_FRAMES];
unsigned tb_n_frames;
uint8_t tb_serial[TB_SERIAL_MAX];
unsigned tb_n_serial;
struct board_sample tb_sample;
uint32_t tb_inputs;
unsigned tb_events[8];
struct bridge tb_bridge;

static void op(char c)
{
    if (tb_n_ops < TB_MAX_OPS)
        tb_ops[tb_n_ops++] = c;
    tb_ops[tb_n_ops] = 0;
}

void board_amp_enable(bool on)
{
    tb_amp = on;
    op(on ? 'E' : 'e');
}

void board_power_outputs(bool pump_run, bool dump_closed)
{
    tb_pump = pump_run;
    tb_dump = dump_closed;
    op(pump_run || dump_closed ? 'P' : 'p');
}

void board_dac_write(const uint16_t codes[BP_VALVES])
{
    memcpy(tb_dac, codes, sizeof tb_dac);
    op('D');
}

void board_adc_sample(struct board_sample *out) { *out = tb_sample; }

uint32_t board_inputs(void) { return tb_inputs; }

int board_can_send(uint32_t id, const uint8_t *data, uint8_t len, bool fd)
{
    if (tb_n_frames >= TB_MAX_FRAMES)
        return -1;
    struct bp_can_frame *f = &tb_frames[tb_n_frames++];
    f->id = id;
    f->len = len;
    f->fd = fd;
    memcpy(f->data, data, len);
    return 0;
}

int board_serial_send(const uint8_t *data, uint16_t len)
{
    if (tb_n_serial + len > TB_SERIAL_MAX)
        return -1;
    memcpy(tb_serial + tb_n_serial, data, len);
    tb_n_serial += len;
    return 0;
}

void board_event(enum bridge_event ev, uint32_t a, uint32_t b)
{
    (void)a;
    (void)b;
    if ((unsigned)ev < 8)
        tb_events[ev]++;
}

void tb_clear(void)
{
    tb_n_ops = 0;
    tb_ops[0] = 0;
    tb_n_frames = 0;
    tb_n_serial = 0;
}

void tb_reset(int transport, uint32_t watchdog_us, int dac_bits, int length_bits, int pressure_bits, uint32_t now)
{
    struct bridge_params p = {(enum bridge_transport)transport, watchdog_us, (uint8_t)dac_bits, (uint8_t)length_bits,
                              (uint8_t)pressure_bits};
    memset(tb_events, 0, sizeof tb_events);
    tb_inputs = 0;
    tb_pump = tb_dump = -1;
    tb_sample.supply = 40000;
    tb_sample.oil_temperature = 20000;
    for (unsigned k = 0; k < BP_VALVES; k++) {
        tb_sample.length[k] = (uint16_t)(1000 + k);
        tb_sample.pressure[k] = (uint16_t)(30000 + k);
    }
    bridge_init(&tb_bridge, &p, now);
    tb_clear();
}

/* ---- flat entry points for ctypes (tests/test_firmware_core.py) ---- */
void tb_can_rx(uint32_t id, int ext, int err, const uint8_t *data, int len, uint32_t now)
{
    bridge_can_rx(&tb_bridge, id, ext != 0, err != 0, data, (uint8_t)len, now);
}

void tb_serial_rx(const uint8_t *data, int n, uint32_t now) { bridge_serial_rx(&tb_bridge, data, (uint32_t)n, now); }

void tb_tick(uint32_t now) { bridge_tick(&tb_bridge, now); }

unsigned tb_frame(unsigned i, uint32_t *id, uint8_t *data)
{
    if (i >= tb_n_frames)
        return 0;
    *id = tb_frames[i].id;
    memcpy(data, tb_frames[i].data, tb_frames[i].len);
    return tb_frames[i].len;
}

unsigned tb_frames_sent(void) { return tb_n_frames; }

unsigned tb_serial_out(uint8_t *out, unsigned max)
{
    unsigned n = tb_n_serial < max ? tb_n_serial : max;
    memcpy(out, tb_serial, n);
    return n;
}

void tb_set_sample(const uint16_t *lengths, const uint16_t *pressures)
{
    memcpy(tb_sample.length, lengths, sizeof tb_sample.length);
    memcpy(tb_sample.pressure, pressures, sizeof tb_sample.pressure);
}

void tb_set_inputs(uint32_t bits) { tb_inputs = bits; }

void tb_set_power_sample(uint16_t supply, uint16_t oil_temperature)
{
    tb_sample.supply = supply;
    tb_sample.oil_temperature = oil_temperature;
}

/* enabled, tripped, armed, faulted, commands, watchdog_trips, frame_errors, amp, dac[6], version,
 * pump_run, dump_closed (the core's), pump, dump (the board's outputs: -1 never written) */
void tb_state(uint32_t *out)
{
    const struct bridge *b = &tb_bridge;
    uint32_t v[8] = {b->enabled, b->tripped, b->armed, b->faulted, b->commands, b->watchdog_trips, b->frame_errors,
                     (uint32_t)tb_amp};
    memcpy(out, v, sizeof v);
    for (unsigned k = 0; k < BP_VALVES; k++)
        out[8 + k] = tb_dac[k];
    out[14] = b->version;
    out[15] = b->pump_run;
    out[16] = b->dump_closed;
    out[17] = (uint32_t)tb_pump;
    out[18] = (uint32_t)tb_dump;
}

const char *tb_op_log(void) { return tb_ops; }

/* out: kind, seq, enable, codes[6], watchdog_ms_x10, version, -, -, pump_run, dump_close */
static void msg_out(const struct bp_msg *m, uint32_t *out)
{
    out[13] = m->pump_run;
    out[14] = m->dump_close;
    out[0] = m->kind;
    out[1] = m->seq;
    out[2] = m->enable;
    for (unsigned k = 0; k < BP_VALVES; k++)
        out[3 + k] = m->code[k];
    out[9] = m->watchdog_ms_x10;
    out[10] = m->version;
}

/* One serial frame (no delimiter) through the decoder: the result; out: kind, seq, enable, codes[6],
 * watchdog_ms_x10, version. */
int tb_serial_decode(const uint8_t *frame, int n, uint32_t *out)
{
    struct bp_msg m;
    memset(&m, 0, sizeof m);
    enum bp_result r = bp_serial_decode(frame, (size_t)n, &m);
    msg_out(&m, out);
    return (int)r;
}

static struct bp_can_asm tb_asm;
static struct bp_deframer tb_deframer;

void tb_decoders_reset(void)
{
    bp_can_asm_init(&tb_asm);
    bp_deframer_init(&tb_deframer);
}

int tb_can_decode(uint32_t id, const uint8_t *data, int len, uint32_t *out)
{
    struct bp_msg m;
    memset(&m, 0, sizeof m);
    enum bp_result r = bp_can_decode_host(&tb_asm, id, data, (uint8_t)len, &m);
    msg_out(&m, out);
    out[11] = tb_asm.incomplete;
    out[12] = tb_asm.duplicates;
    return (int)r;
}

/* Feed one byte to the deframer: result; out as tb_serial_decode's. */
int tb_deframe_byte(uint8_t byte, uint32_t *out)
{
    struct bp_msg m;
    memset(&m, 0, sizeof m);
    enum bp_result r = bp_deframe_byte(&tb_deframer, byte, &m);
    msg_out(&m, out);
    return (int)r;
}

unsigned tb_encode_feedback(int fd, int serial, uint16_t seq, uint8_t flags, const uint16_t *lengths,
                            const uint16_t *pressures, uint8_t *out, int version, uint8_t power, uint16_t supply,
                            uint16_t oil_temperature)
{
    struct bp_feedback fb = {.seq = seq, .flags = flags, .version = (uint8_t)version, .power = power,
                             .supply = supply, .oil_temperature = oil_temperature};
    memcpy(fb.length, lengths, sizeof fb.length);
    memcpy(fb.pressure, pressures, sizeof fb.pressure);
    if (serial)
        return (unsigned)bp_serial_encode_feedback(&fb, out);
    struct bp_can_frame f[3];
    unsigned n = bp_can_encode_feedback(&fb, fd != 0, f), o = 0;
    for (unsigned i = 0; i < n; i++) {   /* id u16 LE, len u8, data */
        out[o++] = (uint8_t)f[i].id;
        out[o++] = (uint8_t)(f[i].id >> 8);
        out[o++] = f[i].len;
        memcpy(out + o, f[i].data, f[i].len);
        o += f[i].len;
    }
    return o;
}
