/* App-channel protocol (format, replay rule and quantisation in safeyaw/protocol.h). */
#include "safeyaw/protocol.h"

#include <math.h>
#include <stddef.h>
#include <string.h>

#define SY_PROTO_SATURATE (1 << 30)

/* The cdef spells these sizes as literals. */
typedef char sy_proto_check_values
    [(sizeof(((sy_protocol_state_t *)0)->replay) == SY_REPLAY_VALUES * sizeof(float)) ? 1 : -1];
typedef char sy_proto_check_part[(sizeof(((sy_msg_replay_state_t *)0)->value) ==
                                  SY_REPLAY_PART_VALUES * sizeof(float))
                                     ? 1
                                     : -1];

/* ---- little-endian byte access ---------------------------------------- */

static void sy_proto_put_u16(uint8_t *p, unsigned v)
{
    p[0] = (uint8_t)(v & 0xFFu);
    p[1] = (uint8_t)((v >> 8) & 0xFFu);
}

static void sy_proto_put_u32(uint8_t *p, uint32_t v)
{
    p[0] = (uint8_t)(v & 0xFFu);
    p[1] = (uint8_t)((v >> 8) & 0xFFu);
    p[2] = (uint8_t)((v >> 16) & 0xFFu);
    p[3] = (uint8_t)((v >> 24) & 0xFFu);
}

static void sy_proto_put_f32(uint8_t *p, float x)
{
    uint32_t bits;
    memcpy(&bits, &x, sizeof bits);
    sy_proto_put_u32(p, bits);
}

static unsigned sy_proto_get_u16(const uint8_t *p)
{
    return (unsigned)p[0] | ((unsigned)p[1] << 8);
}

static int sy_proto_get_i16(const uint8_t *p)
{
    unsigned u = sy_proto_get_u16(p);
    return u >= 32768u ? (int)u - 65536 : (int)u;
}

static uint32_t sy_proto_get_u32(const uint8_t *p)
{
    return (uint32_t)p[0] | ((uint32_t)p[1] << 8) | ((uint32_t)p[2] << 16) | ((uint32_t)p[3] << 24);
}

static float sy_proto_get_f32(const uint8_t *p)
{
    uint32_t bits = sy_proto_get_u32(p);
    float x;
    memcpy(&x, &bits, sizeof x);
    return x;
}

static int sy_proto_get_i8(const uint8_t *p)
{
    return p[0] >= 128u ? (int)p[0] - 256 : (int)p[0];
}

/* ---- quantisation -------------------------------------------------------- */

/* q = x * scale rounded to nearest, ties away from zero (the product rounded
 * to float32 first), refused unless in [lo, hi]. */
static sy_status_t sy_proto_quantise(float x, float scale, int lo, int hi, int *q)
{
    float y, a, frac;
    int n;
    if (!isfinite(x)) {
        return SY_ERR_NONFINITE;
    }
    y = x * scale;
    a = fabsf(y);
    if (!(a < 65536.0f)) {
        return SY_ERR_RANGE;
    }
    n = (int)a; /* exact: a < 2^16 */
    frac = a - (float)n;
    if (frac >= 0.5f) {
        ++n;
    }
    if (y < 0.0f) {
        n = -n;
    }
    if (n < lo || n > hi) {
        return SY_ERR_RANGE;
    }
    *q = n;
    return SY_OK;
}

static int sy_proto_in(int v, int lo, int hi)
{
    return v >= lo && v <= hi;
}

/* ---- checks shared by the encoder and apply ----------------------------- */

static sy_status_t sy_proto_check_detection(const sy_msg_detection_t *d, int q[6])
{
    sy_status_t st;
    int k;
    if (!isfinite(d->position_m[0]) || !isfinite(d->position_m[1]) || !isfinite(d->position_m[2])) {
        return SY_ERR_NONFINITE;
    }
    if (!sy_proto_in(d->id, 0, 65535) || !sy_proto_in(d->has_velocity, 0, 1)) {
        return SY_ERR_RANGE;
    }
    for (k = 0; k < 3; ++k) {
        q[k] = 0;
        if (d->has_velocity) {
            st = sy_proto_quantise(d->velocity_m_s[k], 1000.0f, -32767, 32767, &q[k]);
            if (st != SY_OK) {
                return st;
            }
        }
    }
    st = sy_proto_quantise(d->radius_m, 1000.0f, 0, 65535, &q[3]);
    if (st != SY_OK) {
        return st;
    }
    st = sy_proto_quantise(d->age_s, 10000.0f, 0, 65535, &q[4]);
    if (st != SY_OK) {
        return st;
    }
    q[5] = 0;
    return SY_OK;
}

static sy_status_t sy_proto_check_telemetry(const sy_msg_telemetry_t *t)
{
    if (!isfinite(t->psi_d_rad) || !isfinite(t->gamma_max) || !isfinite(t->delta) ||
        !isfinite(t->min_h_m_s2)) {
        return SY_ERR_NONFINITE;
    }
    if (!sy_proto_in(t->qp_status, -128, 127) ||
        !sy_proto_in(t->track_count, 0, SY_MAX_OBSTACLES) ||
        !sy_proto_in(t->compute_us, 0, 65535)) {
        return SY_ERR_RANGE;
    }
    return SY_OK;
}

static sy_status_t sy_proto_check_ack(const sy_msg_ack_t *a)
{
    if (!sy_proto_in(a->acked_seq, 0, 65535) || !sy_proto_in(a->last_seq, 0, 65535) ||
        !sy_proto_in(a->last_valid, 0, 1) || !sy_proto_in(a->status, -128, 127) ||
        !sy_proto_in(a->track_count, 0, SY_MAX_OBSTACLES)) {
        return SY_ERR_RANGE;
    }
    return SY_OK;
}

static sy_status_t sy_proto_check_replay_state(const sy_msg_replay_state_t *r)
{
    int k;
    for (k = 0; k < SY_REPLAY_PART_VALUES; ++k) {
        if (!isfinite(r->value[k])) {
            return SY_ERR_NONFINITE;
        }
    }
    if (!sy_proto_in(r->step, 0, 255) || !sy_proto_in(r->part, 0, SY_REPLAY_PARTS - 1)) {
        return SY_ERR_RANGE;
    }
    return SY_OK;
}

static sy_status_t sy_proto_check_replay_step(const sy_msg_replay_step_t *r)
{
    if (!sy_proto_in(r->step, 0, 65535) || (r->flags & ~(SY_REPLAY_YAW_D | SY_REPLAY_FRESH)) != 0) {
        return SY_ERR_RANGE;
    }
    return SY_OK;
}

static sy_status_t sy_proto_check_replay_result(const sy_msg_replay_result_t *r)
{
    if (!isfinite(r->psi_d_rad) || !isfinite(r->mu_m_s2[0]) || !isfinite(r->mu_m_s2[1]) ||
        !isfinite(r->mu_m_s2[2])) {
        return SY_ERR_NONFINITE;
    }
    if (!sy_proto_in(r->step, 0, 65535) || !sy_proto_in(r->status, -128, 127) ||
        !sy_proto_in(r->qp_status, -128, 127) || !sy_proto_in(r->compute_us, 0, 65535)) {
        return SY_ERR_RANGE;
    }
    return SY_OK;
}

static int sy_proto_length(int type)
{
    switch (type) {
    case SY_MSG_DETECTION: return SY_PROTOCOL_LEN_DETECTION;
    case SY_MSG_CLEAR:
    case SY_MSG_RESET:
    case SY_MSG_PING: return SY_PROTOCOL_HEADER_LEN;
    case SY_MSG_REMOVE: return SY_PROTOCOL_LEN_REMOVE;
    case SY_MSG_ACK: return SY_PROTOCOL_LEN_ACK;
    case SY_MSG_TELEMETRY: return SY_PROTOCOL_LEN_TELEMETRY;
    case SY_MSG_REPLAY_STATE: return SY_PROTOCOL_LEN_REPLAY_STATE;
    case SY_MSG_REPLAY_STEP: return SY_PROTOCOL_LEN_REPLAY_STEP;
    case SY_MSG_REPLAY_RESULT: return SY_PROTOCOL_LEN_REPLAY_RESULT;
    default: return -1;
    }
}

/* ---- replay mode ---------------------------------------------------------- */

static void sy_proto_replay_leave(sy_protocol_state_t *state)
{
    state->replay_mode = 0;
    state->replay_parts = 0;
    state->replay_ready = 0;
}

/* Empty table whose update clock restarts (sy_tracks_init with its params). */
static sy_status_t sy_proto_tracks_restart(sy_tracks_t *tracks)
{
    const sy_tracks_params_t params = tracks->params;
    return sy_tracks_init(tracks, &params);
}

static sy_status_t sy_proto_replay_store(sy_protocol_state_t *state, const sy_msg_replay_state_t *r,
                                         sy_tracks_t *tracks)
{
    sy_status_t st = SY_OK;
    int k;
    if (r->part == 0 && !(r->value[0] >= 0.0f && r->value[0] <= SY_TRACK_TIME_MAX_S)) {
        return SY_ERR_RANGE; /* t outside the tracks' time range */
    }
    if (!state->replay_mode) {
        /* the replayed time replaces the app clock: a fresh table */
        st = sy_proto_tracks_restart(tracks);
        if (st < 0) {
            return st;
        }
        state->replay_mode = 1;
        state->replay_parts = 0;
        state->replay_clock_s = 0.0f;
    }
    if (r->step != state->replay_step) {
        state->replay_step = r->step;
        state->replay_parts = 0;
    }
    for (k = 0; k < SY_REPLAY_PART_VALUES; ++k) {
        state->replay[SY_REPLAY_PART_VALUES * r->part + k] = r->value[k];
    }
    state->replay_parts |= 1 << r->part;
    if (r->part == 0) {
        state->replay_clock_s = r->value[0];
    }
    return st;
}

/* ---- public API ----------------------------------------------------------- */

sy_status_t sy_protocol_state_init(sy_protocol_state_t *state)
{
    if (state == NULL) {
        return SY_ERR_NULL;
    }
    state->synced = 0;
    state->last_seq = 0;
    state->accepted = 0;
    state->rejected = 0;
    memset(state->replay, 0, sizeof state->replay);
    state->replay_clock_s = 0.0f;
    state->replay_step = 0;
    memset(&state->replay_pending, 0, sizeof state->replay_pending);
    sy_proto_replay_leave(state);
    return SY_OK;
}

sy_status_t sy_protocol_encode(const sy_message_t *msg, uint8_t *buf, int cap, int *len)
{
    sy_status_t st = SY_OK;
    int n, k, q[6];
    if (msg == NULL || buf == NULL || len == NULL) {
        return SY_ERR_NULL;
    }
    n = sy_proto_length(msg->type);
    if (n < 0) {
        return SY_ERR_PROTOCOL;
    }
    if (!sy_proto_in(msg->seq, 0, 65535)) {
        return SY_ERR_RANGE;
    }
    /* validate everything before the first byte is written */
    switch (msg->type) {
    case SY_MSG_DETECTION: st = sy_proto_check_detection(&msg->detection, q); break;
    case SY_MSG_REMOVE: st = sy_proto_in(msg->remove_id, 0, 65535) ? SY_OK : SY_ERR_RANGE; break;
    case SY_MSG_ACK: st = sy_proto_check_ack(&msg->ack); break;
    case SY_MSG_TELEMETRY: st = sy_proto_check_telemetry(&msg->telemetry); break;
    case SY_MSG_REPLAY_STATE: st = sy_proto_check_replay_state(&msg->replay_state); break;
    case SY_MSG_REPLAY_STEP: st = sy_proto_check_replay_step(&msg->replay_step); break;
    case SY_MSG_REPLAY_RESULT: st = sy_proto_check_replay_result(&msg->replay_result); break;
    default: break;
    }
    if (st != SY_OK) {
        return st;
    }
    if (n > SY_APPCHANNEL_MTU || n > cap) {
        return SY_ERR_COUNT;
    }
    buf[0] = (uint8_t)SY_PROTOCOL_VERSION;
    buf[1] = (uint8_t)msg->type;
    sy_proto_put_u16(buf + 2, (unsigned)msg->seq);
    switch (msg->type) {
    case SY_MSG_DETECTION:
        sy_proto_put_u16(buf + 4, (unsigned)msg->detection.id);
        buf[6] = (uint8_t)(msg->detection.has_velocity ? 1u : 0u);
        for (k = 0; k < 3; ++k) {
            sy_proto_put_f32(buf + 7 + 4 * k, msg->detection.position_m[k]);
            sy_proto_put_u16(buf + 19 + 2 * k, (unsigned)(q[k] & 0xFFFF));
        }
        sy_proto_put_u16(buf + 25, (unsigned)q[3]);
        sy_proto_put_u16(buf + 27, (unsigned)q[4]);
        break;
    case SY_MSG_REMOVE: sy_proto_put_u16(buf + 4, (unsigned)msg->remove_id); break;
    case SY_MSG_ACK:
        sy_proto_put_u16(buf + 4, (unsigned)msg->ack.acked_seq);
        sy_proto_put_u16(buf + 6, (unsigned)msg->ack.last_seq);
        buf[8] = (uint8_t)(msg->ack.status & 0xFF);
        buf[9] = (uint8_t)msg->ack.track_count;
        buf[10] = (uint8_t)(msg->ack.last_valid ? 1u : 0u);
        break;
    case SY_MSG_TELEMETRY:
        sy_proto_put_u32(buf + 4, msg->telemetry.time_us);
        sy_proto_put_f32(buf + 8, msg->telemetry.psi_d_rad);
        sy_proto_put_f32(buf + 12, msg->telemetry.gamma_max);
        sy_proto_put_f32(buf + 16, msg->telemetry.delta);
        sy_proto_put_f32(buf + 20, msg->telemetry.min_h_m_s2);
        buf[24] = (uint8_t)(msg->telemetry.qp_status & 0xFF);
        buf[25] = (uint8_t)msg->telemetry.track_count;
        sy_proto_put_u16(buf + 26, (unsigned)msg->telemetry.compute_us);
        break;
    case SY_MSG_REPLAY_STATE:
        buf[4] = (uint8_t)msg->replay_state.step;
        buf[5] = (uint8_t)msg->replay_state.part;
        for (k = 0; k < SY_REPLAY_PART_VALUES; ++k) {
            sy_proto_put_f32(buf + 6 + 4 * k, msg->replay_state.value[k]);
        }
        break;
    case SY_MSG_REPLAY_STEP:
        sy_proto_put_u16(buf + 4, (unsigned)msg->replay_step.step);
        buf[6] = (uint8_t)msg->replay_step.flags;
        break;
    case SY_MSG_REPLAY_RESULT: {
        const sy_msg_replay_result_t *r = &msg->replay_result;
        sy_proto_put_u16(buf + 4, (unsigned)r->step);
        buf[6] = (uint8_t)(r->status & 0xFF);
        buf[7] = (uint8_t)(r->qp_status & 0xFF);
        sy_proto_put_f32(buf + 8, r->psi_d_rad);
        for (k = 0; k < 3; ++k) {
            sy_proto_put_f32(buf + 12 + 4 * k, r->mu_m_s2[k]);
        }
        sy_proto_put_u16(buf + 24, (unsigned)r->compute_us);
        sy_proto_put_u32(buf + 26, r->cycles);
        break;
    }
    default: break;
    }
    *len = n;
    return SY_OK;
}

/* The payloads of sy_protocol_decode, each from the byte after the header; a
 * negative status for a field outside its rule (protocol.h). */
static sy_status_t decode_detection(const uint8_t *buf, sy_msg_detection_t *d)
{
    const unsigned flags = buf[6];
    if (flags & ~1u) {
        return SY_ERR_PROTOCOL;
    }
    d->id = (int)sy_proto_get_u16(buf + 4);
    d->has_velocity = (int)(flags & 1u);
    for (int k = 0; k < 3; ++k) {
        const int v = sy_proto_get_i16(buf + 19 + 2 * k);
        d->position_m[k] = sy_proto_get_f32(buf + 7 + 4 * k);
        if (!isfinite(d->position_m[k]) || v == -32768 || (!d->has_velocity && v != 0)) {
            return SY_ERR_PROTOCOL;
        }
        d->velocity_m_s[k] = (float)v / 1000.0f;
    }
    d->radius_m = (float)sy_proto_get_u16(buf + 25) / 1000.0f;
    d->age_s = (float)sy_proto_get_u16(buf + 27) / 10000.0f;
    return SY_OK;
}

static sy_status_t decode_ack(const uint8_t *buf, sy_msg_ack_t *ack)
{
    ack->acked_seq = (int)sy_proto_get_u16(buf + 4);
    ack->last_seq = (int)sy_proto_get_u16(buf + 6);
    ack->status = sy_proto_get_i8(buf + 8);
    ack->track_count = buf[9];
    if (buf[10] & ~1u || ack->track_count > SY_MAX_OBSTACLES) {
        return SY_ERR_PROTOCOL;
    }
    ack->last_valid = buf[10] & 1u;
    return SY_OK;
}

static sy_status_t decode_telemetry(const uint8_t *buf, sy_msg_telemetry_t *t)
{
    t->time_us = sy_proto_get_u32(buf + 4);
    t->psi_d_rad = sy_proto_get_f32(buf + 8);
    t->gamma_max = sy_proto_get_f32(buf + 12);
    t->delta = sy_proto_get_f32(buf + 16);
    t->min_h_m_s2 = sy_proto_get_f32(buf + 20);
    t->qp_status = sy_proto_get_i8(buf + 24);
    t->track_count = buf[25];
    t->compute_us = (int)sy_proto_get_u16(buf + 26);
    return sy_proto_check_telemetry(t) == SY_OK ? SY_OK : SY_ERR_PROTOCOL;
}

static sy_status_t decode_replay_state(const uint8_t *buf, sy_msg_replay_state_t *r)
{
    r->step = buf[4];
    r->part = buf[5];
    for (int k = 0; k < SY_REPLAY_PART_VALUES; ++k) {
        r->value[k] = sy_proto_get_f32(buf + 6 + 4 * k);
    }
    return sy_proto_check_replay_state(r) == SY_OK ? SY_OK : SY_ERR_PROTOCOL;
}

static sy_status_t decode_replay_step(const uint8_t *buf, sy_msg_replay_step_t *r)
{
    r->step = (int)sy_proto_get_u16(buf + 4);
    r->flags = buf[6];
    return sy_proto_check_replay_step(r) == SY_OK ? SY_OK : SY_ERR_PROTOCOL;
}

static sy_status_t decode_replay_result(const uint8_t *buf, sy_msg_replay_result_t *r)
{
    r->step = (int)sy_proto_get_u16(buf + 4);
    r->status = sy_proto_get_i8(buf + 6);
    r->qp_status = sy_proto_get_i8(buf + 7);
    r->psi_d_rad = sy_proto_get_f32(buf + 8);
    for (int k = 0; k < 3; ++k) {
        r->mu_m_s2[k] = sy_proto_get_f32(buf + 12 + 4 * k);
    }
    r->compute_us = (int)sy_proto_get_u16(buf + 24);
    r->cycles = sy_proto_get_u32(buf + 26);
    return sy_proto_check_replay_result(r) == SY_OK ? SY_OK : SY_ERR_PROTOCOL;
}

sy_status_t sy_protocol_decode(const uint8_t *buf, int len, sy_message_t *out)
{
    sy_message_t m;
    sy_status_t s = SY_OK;
    if (out == NULL || (buf == NULL && len > 0)) {
        return SY_ERR_NULL;
    }
    if (buf == NULL || len < SY_PROTOCOL_HEADER_LEN || len > SY_APPCHANNEL_MTU) {
        return SY_ERR_PROTOCOL;
    }
    if (buf[0] != SY_PROTOCOL_VERSION || sy_proto_length(buf[1]) != len) {
        return SY_ERR_PROTOCOL;
    }
    memset(&m, 0, sizeof m);
    m.version = buf[0];
    m.type = buf[1];
    m.seq = (int)sy_proto_get_u16(buf + 2);
    switch (m.type) {
    case SY_MSG_DETECTION: s = decode_detection(buf, &m.detection); break;
    case SY_MSG_REMOVE: m.remove_id = (int)sy_proto_get_u16(buf + 4); break;
    case SY_MSG_ACK: s = decode_ack(buf, &m.ack); break;
    case SY_MSG_TELEMETRY: s = decode_telemetry(buf, &m.telemetry); break;
    case SY_MSG_REPLAY_STATE: s = decode_replay_state(buf, &m.replay_state); break;
    case SY_MSG_REPLAY_STEP: s = decode_replay_step(buf, &m.replay_step); break;
    case SY_MSG_REPLAY_RESULT: s = decode_replay_result(buf, &m.replay_result); break;
    default: break; /* CLEAR, RESET, PING: header only */
    }
    if (s != SY_OK) {
        return s;
    }
    *out = m;
    return SY_OK;
}

sy_status_t sy_protocol_replay_input(sy_protocol_state_t *state, const sy_tracks_t *tracks,
                                     sy_controller_input_t *in, sy_msg_replay_step_t *step)
{
    const float *v;
    int k;
    if (state == NULL || tracks == NULL || in == NULL || step == NULL) {
        return SY_ERR_NULL;
    }
    if (!state->replay_ready) {
        return SY_ERR_COUNT;
    }
    v = state->replay;
    in->t_s = v[0];
    for (k = 0; k < 3; ++k) {
        in->r_m[k] = v[1 + k];
        in->v_m_s[k] = v[4 + k];
        in->w_rad_s[k] = v[11 + k];
        in->r_d_m[k] = v[14 + k];
        in->v_d_m_s[k] = v[17 + k];
        in->a_d_m_s2[k] = v[20 + k];
    }
    for (k = 0; k < 4; ++k) {
        in->q[k] = v[7 + k];
    }
    in->has_yaw_d = (state->replay_pending.flags & SY_REPLAY_YAW_D) ? 1 : 0;
    in->yaw_d_rad = in->has_yaw_d ? v[23] : 0.0f;
    *step = state->replay_pending;
    state->replay_ready = 0;
    return sy_tracks_predict(tracks, in->t_s, &in->obstacles);
}

/* Replay rule of protocol.h: 1 if seq may be accepted. */
static int sy_proto_fresh(const sy_protocol_state_t *state, int type, int seq)
{
    unsigned d;
    if (!state->synced) {
        return 1;
    }
    d = ((unsigned)seq - (unsigned)state->last_seq) & 0xFFFFu;
    if (type == SY_MSG_RESET) {
        return d != 0u;
    }
    return d >= 1u && d <= (unsigned)SY_PROTOCOL_SEQ_WINDOW;
}

sy_status_t sy_protocol_apply(sy_protocol_state_t *state, const sy_message_t *msg,
                              sy_tracks_t *tracks, float t_s)
{
    sy_status_t st = SY_OK;
    int q[6];
    if (state == NULL || msg == NULL || tracks == NULL) {
        return SY_ERR_NULL;
    }
    if (!isfinite(t_s)) {
        return SY_ERR_NONFINITE;
    }
    if (msg->version != SY_PROTOCOL_VERSION || !sy_proto_in(msg->seq, 0, 65535) ||
        !sy_proto_in(state->last_seq, 0, 65535) ||
        (msg->type == SY_MSG_DETECTION && sy_proto_check_detection(&msg->detection, q) != SY_OK) ||
        (msg->type == SY_MSG_REMOVE && !sy_proto_in(msg->remove_id, 0, 65535)) ||
        (msg->type == SY_MSG_REPLAY_STATE &&
         sy_proto_check_replay_state(&msg->replay_state) != SY_OK) ||
        (msg->type == SY_MSG_REPLAY_STEP &&
         sy_proto_check_replay_step(&msg->replay_step) != SY_OK) ||
        !(msg->type >= SY_MSG_DETECTION && msg->type <= SY_MSG_REPLAY_STEP) ||
        !sy_proto_fresh(state, msg->type, msg->seq)) {
        if (state->rejected < SY_PROTO_SATURATE) {
            state->rejected++;
        }
        return SY_ERR_PROTOCOL;
    }
    switch (msg->type) {
    case SY_MSG_DETECTION: {
        sy_detection_t d;
        int k;
        d.id = msg->detection.id;
        for (k = 0; k < 3; ++k) {
            d.position_m[k] = msg->detection.position_m[k];
            d.velocity_m_s[k] = msg->detection.has_velocity ? msg->detection.velocity_m_s[k] : 0.0f;
        }
        d.has_velocity = msg->detection.has_velocity;
        d.radius_m = msg->detection.radius_m;
        d.t_s = (state->replay_mode ? state->replay_clock_s : t_s) - msg->detection.age_s;
        if (d.t_s < 0.0f) {
            d.t_s = 0.0f;
        }
        st = sy_tracks_update(tracks, &d, state->replay_mode ? state->replay_clock_s : t_s);
        break;
    }
    case SY_MSG_CLEAR: st = sy_tracks_clear(tracks); break;
    case SY_MSG_RESET:
        if (state->replay_mode) {
            /* back to the app clock: a fresh table (its clock restarts) */
            sy_proto_replay_leave(state);
            st = sy_proto_tracks_restart(tracks);
        } else {
            st = sy_tracks_clear(tracks);
        }
        break;
    case SY_MSG_REMOVE: st = sy_tracks_remove(tracks, msg->remove_id); break;
    case SY_MSG_REPLAY_STATE: st = sy_proto_replay_store(state, &msg->replay_state, tracks); break;
    case SY_MSG_REPLAY_STEP: {
        const sy_msg_replay_step_t *r = &msg->replay_step;
        if (!state->replay_mode || state->replay_parts != (1 << SY_REPLAY_PARTS) - 1 ||
            (r->step & 0xFF) != state->replay_step) {
            st = SY_ERR_COUNT; /* parts missing for this step */
        } else {
            state->replay_pending = *r;
            state->replay_ready = 1;
        }
        break;
    }
    default: break; /* PING */
    }
    state->synced = 1;
    state->last_seq = msg->seq;
    if (state->accepted < SY_PROTO_SATURATE) {
        state->accepted++;
    }
    return st;
}

sy_status_t sy_protocol_handle(sy_protocol_state_t *state, const uint8_t *buf, int len,
                               sy_tracks_t *tracks, float t_s, int reply_seq, sy_message_t *ack)
{
    sy_message_t m;
    sy_status_t st;
    if (state == NULL || tracks == NULL) {
        return SY_ERR_NULL;
    }
    st = sy_protocol_decode(buf, len, &m);
    if (st == SY_OK) {
        st = sy_protocol_apply(state, &m, tracks, t_s);
    } else if (state->rejected < SY_PROTO_SATURATE) {
        state->rejected++;
    }
    if (ack != NULL) {
        int count = tracks->count;
        memset(ack, 0, sizeof *ack);
        ack->version = SY_PROTOCOL_VERSION;
        ack->type = SY_MSG_ACK;
        ack->seq = reply_seq & 0xFFFF;
        ack->ack.acked_seq =
            (buf != NULL && len >= SY_PROTOCOL_HEADER_LEN) ? (int)sy_proto_get_u16(buf + 2) : 0;
        ack->ack.last_seq = state->last_seq & 0xFFFF;
        ack->ack.last_valid = state->synced ? 1 : 0;
        ack->ack.status = (int)st;
        ack->ack.track_count =
            count < 0 ? 0 : (count > SY_MAX_OBSTACLES ? SY_MAX_OBSTACLES : count);
    }
    return st;
}
