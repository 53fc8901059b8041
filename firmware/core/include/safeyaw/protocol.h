/* App-channel protocol between the host (cflib) and the Crazyflie app.
 *
 * Binary, little-endian, one message per packet, every packet <= 30 bytes
 * (SY_APPCHANNEL_MTU: the Crazyflie truncates longer packets silently, so the
 * encoder refuses them). Every packet starts with the same 4-byte header:
 *
 *   off size field
 *   0   u8   version  SY_PROTOCOL_VERSION (1); any other value is rejected
 *   1   u8   type     sy_msg_type_t
 *   2   u16  seq      sender's sequence number (wraps at 65536)
 *
 * Host -> app (type, total length, payload from offset 4):
 *   0x01 DETECTION 29 B: u16 id, u8 flags (bit 0: velocity valid, bits 1-7
 *        zero), f32 x3 position [m] (world frame), i16 x3 velocity [mm/s]
 *        (zero when not valid), u16 radius [mm], u16 age [0.1 ms] (time from
 *        the observation to the sending of the packet; the app stamps the
 *        detection at receive time - age).
 *   0x02 CLEAR      4 B: remove every track (start of a new batch).
 *   0x03 RESET      4 B: remove every track and resynchronise the sequence
 *        number (see the replay rule).
 *   0x04 REMOVE     6 B: u16 id.
 *   0x05 PING       4 B: no effect; the app answers with an ACK.
 *   0x06 REPLAY_STATE 30 B: u8 step (low 8 bits of the replay step), u8 part
 *        in [0, 3], f32 x6: values 6 part .. 6 part + 5 of the replay vector
 *        (finite). Replay vector (SY_REPLAY_VALUES = 24, world frame, SI):
 *        0 t [s] (>= 0), 1-3 r [m], 4-6 v [m/s], 7-10 q [w, x, y, z], 11-13
 *        body rates [rad/s], 14-16 r_d [m], 17-19 v_d [m/s], 20-22 a_d
 *        [m/s^2], 23 setpoint yaw [rad] (used iff the step's bit 0).
 *   0x07 REPLAY_STEP  7 B: u16 step, u8 flags (bit 0: value 23 is the setpoint
 *        yaw; bit 1: fresh controller state, the first step of a replay;
 *        bits 2-7 zero). Runs one controller step on the four parts of this
 *        step (low 8 bits) and the tracks; the app answers with a
 *        REPLAY_RESULT.
 * App -> host:
 *   0x81 ACK       11 B: u16 acked_seq (the answered packet's seq, 0 if it had
 *        none), u16 last_seq (last accepted host seq), i8 status (sy_status_t
 *        of handling the packet), u8 track count, u8 flags (bit 0: last_seq
 *        valid, i.e. some packet was accepted since boot; bits 1-7 zero).
 *   0x82 TELEMETRY 28 B: u32 time [us] (app clock, wraps), f32 psi_d [rad],
 *        f32 Gamma_max, f32 delta (CLF slack), f32 min h [m/s^2] (FLT_MAX with
 *        no obstacle), i8 QP status (sy_status_t), u8 track count,
 *        u16 compute time of the last step [us].
 *   0x83 REPLAY_RESULT 30 B: u16 step, i8 step status (sy_status_t of
 *        sy_controller_step, or of the track prediction when that failed),
 *        i8 QP status, f32 psi_d [rad], f32 x3 mu [m/s^2], u16 compute time
 *        [us], u32 compute time [DWT cycles] (0 where there is no counter).
 *
 * Replay (hardware in the loop): the first REPLAY_STATE after boot or RESET
 * enters replay mode and re-initialises the track table (its clock restarts
 * with the replayed time); in replay mode detections are stamped on the replay
 * clock (the t of the latest part 0) instead of the app's clock. A RESET
 * leaves replay mode and re-initialises the table again. A REPLAY_STEP whose
 * four parts have not all arrived for its step is refused with SY_ERR_COUNT
 * (a table-like error: the seq is consumed). The controller side takes the
 * pending step with sy_protocol_replay_input.
 *
 * Decoding (sy_protocol_decode) rejects with SY_ERR_PROTOCOL, output
 * untouched: len outside [4, 30], a version other than 1, an unknown type, a
 * length other than the type's, non-zero reserved flag bits, NaN or infinite
 * floats, a velocity of -32768 (outside the encoder's range) or a non-zero
 * velocity with the valid bit clear, a track count above SY_MAX_OBSTACLES.
 *
 * Replay rule (sy_protocol_apply, per sy_protocol_state_t): let last be the
 * last accepted seq. Before any packet is accepted (after init), any seq is
 * accepted. Afterwards a packet other than RESET is accepted only if it is
 * newer in serial-number arithmetic (RFC 1982): d = (seq - last) mod 65536
 * must be in [1, 32767]. So duplicates (d = 0, e.g. a radio retransmission)
 * and older packets are replays; gaps (lost packets) are fine. A RESET is
 * accepted with any seq except last (a duplicated RESET must not clear
 * tracks added after it), so a restarted host resynchronises with a RESET.
 * Replays, app -> host types and malformed messages are SY_ERR_PROTOCOL and
 * change neither the replay state (synced, last_seq) nor the table; only the
 * rejected counter counts them. A well-formed, fresh packet that
 * the table rejects (SY_ERR_RANGE, SY_ERR_COUNT, ...) still consumes its seq;
 * the table is unchanged and the status goes back in the ACK.
 *
 * Quantisation of the encoders (C and Python alike): velocity, radius and age
 * round to the nearest step, ties away from zero; values outside the field
 * (|v| > 32.767 m/s, radius > 65.535 m, age > 6.5535 s, negative radius or
 * age) are refused with SY_ERR_RANGE. Decoded values are the integer divided
 * by 1000 (or 10000 for the age) in float32.
 */
#ifndef SAFEYAW_PROTOCOL_H
#define SAFEYAW_PROTOCOL_H

#include <stdint.h>

#include "safeyaw/config.h"
#include "safeyaw/controller.h"
#include "safeyaw/status.h"
#include "safeyaw/tracks.h"

#define SY_APPCHANNEL_MTU         30 /* bytes per app-channel packet (longer ones are truncated) */
#define SY_PROTOCOL_VERSION       1  /* byte 0 of every packet */
#define SY_PROTOCOL_HEADER_LEN    4  /* version, type, seq */
#define SY_PROTOCOL_SEQ_WINDOW    32767 /* largest accepted (seq - last) mod 65536 */
#define SY_PROTOCOL_LEN_DETECTION 29
#define SY_PROTOCOL_LEN_REMOVE    6
#define SY_PROTOCOL_LEN_ACK       11
#define SY_PROTOCOL_LEN_TELEMETRY 28
#define SY_PROTOCOL_LEN_REPLAY_STATE  30
#define SY_PROTOCOL_LEN_REPLAY_STEP   7
#define SY_PROTOCOL_LEN_REPLAY_RESULT 30
#define SY_REPLAY_PARTS               4  /* REPLAY_STATE parts per step */
#define SY_REPLAY_PART_VALUES         6  /* f32 values per part */
#define SY_REPLAY_VALUES              24 /* SY_REPLAY_PARTS * SY_REPLAY_PART_VALUES */
#define SY_REPLAY_YAW_D               1  /* REPLAY_STEP flag: value 23 is the setpoint yaw */
#define SY_REPLAY_FRESH               2  /* REPLAY_STEP flag: fresh controller state */

/* SY_CDEF_BEGIN */
typedef enum {
    SY_MSG_DETECTION = 1,      /* host -> app: one obstacle detection */
    SY_MSG_CLEAR = 2,          /* host -> app: remove every track */
    SY_MSG_RESET = 3,          /* host -> app: clear and resynchronise seq */
    SY_MSG_REMOVE = 4,         /* host -> app: remove one id */
    SY_MSG_PING = 5,           /* host -> app: no effect, answered by an ACK */
    SY_MSG_REPLAY_STATE = 6,   /* host -> app: one part of a replayed state */
    SY_MSG_REPLAY_STEP = 7,    /* host -> app: run one replayed controller step */
    SY_MSG_ACK = 129,          /* app -> host: result of one packet */
    SY_MSG_TELEMETRY = 130,    /* app -> host: fast controller telemetry */
    SY_MSG_REPLAY_RESULT = 131 /* app -> host: result of a replayed step */
} sy_msg_type_t;

typedef struct {
    int id;                /* obstacle id, [0, 65535] [-] */
    int has_velocity;      /* 1: velocity_m_s is measured, 0: estimated by the tracks [-] */
    float position_m[3];   /* centre, world frame, finite [m] */
    float velocity_m_s[3]; /* velocity, |each| <= 32.767, 1 mm/s steps (0 if not valid) [m/s] */
    float radius_m;        /* radius, [0, 65.535], 1 mm steps [m] */
    float age_s;           /* observation to sending, [0, 6.5535], 0.1 ms steps [s] */
} sy_msg_detection_t;

typedef struct {
    int acked_seq;   /* seq of the answered packet, [0, 65535] (0 if it had none) [-] */
    int last_seq;    /* last accepted host seq, [0, 65535] [-] */
    int last_valid;  /* 1 if some packet was accepted since init [-] */
    int status;      /* sy_status_t of handling the packet, [-128, 127] [-] */
    int track_count; /* live tracks after handling, [0, SY_MAX_OBSTACLES] [-] */
} sy_msg_ack_t;

typedef struct {
    uint32_t time_us; /* app clock at the step (wraps after 71.6 min) [us] */
    float psi_d_rad;  /* desired yaw psi_d [rad] */
    float gamma_max;  /* Gamma_max of the yaw search [density units] */
    float delta;      /* CLF slack of the QP [V/s] */
    float min_h_m_s2; /* smallest CBF value h_k, FLT_MAX with no obstacle [m/s^2] */
    int qp_status;    /* sy_status_t of the QP, [-128, 127] [-] */
    int track_count;  /* tracks used by the step, [0, SY_MAX_OBSTACLES] [-] */
    int compute_us;   /* compute time of the step, [0, 65535] [us] */
} sy_msg_telemetry_t;

typedef struct {
    int step;       /* low 8 bits of the replay step, [0, 255] [-] */
    int part;       /* [0, SY_REPLAY_PARTS) [-] */
    float value[6]; /* SY_REPLAY_PART_VALUES values of the replay vector, finite */
} sy_msg_replay_state_t;

typedef struct {
    int step;  /* replay step, [0, 65535] [-] */
    int flags; /* SY_REPLAY_YAW_D | SY_REPLAY_FRESH bits [-] */
} sy_msg_replay_step_t;

typedef struct {
    int step;         /* step answered, [0, 65535] [-] */
    int status;       /* sy_status_t of the step, [-128, 127] [-] */
    int qp_status;    /* sy_status_t of the QP, [-128, 127] [-] */
    float psi_d_rad;  /* desired yaw psi_d [rad] */
    float mu_m_s2[3]; /* filtered virtual acceleration mu [m/s^2] */
    int compute_us;   /* compute time of the step, [0, 65535] [us] */
    uint32_t cycles;  /* compute time in DWT cycles, 0 without a counter [-] */
} sy_msg_replay_result_t;

/* One decoded packet. Only the member of its type is meaningful. */
typedef struct {
    int version;                          /* SY_PROTOCOL_VERSION [-] */
    int type;                             /* sy_msg_type_t [-] */
    int seq;                              /* sender's sequence number, [0, 65535] [-] */
    sy_msg_detection_t detection;         /* SY_MSG_DETECTION */
    int remove_id;                        /* SY_MSG_REMOVE: id, [0, 65535] [-] */
    sy_msg_ack_t ack;                     /* SY_MSG_ACK */
    sy_msg_telemetry_t telemetry;         /* SY_MSG_TELEMETRY */
    sy_msg_replay_state_t replay_state;   /* SY_MSG_REPLAY_STATE */
    sy_msg_replay_step_t replay_step;     /* SY_MSG_REPLAY_STEP */
    sy_msg_replay_result_t replay_result; /* SY_MSG_REPLAY_RESULT */
} sy_message_t;

/* Receiver state of the replay rule (one per link). */
typedef struct {
    int synced;           /* 1 once a packet was accepted [-] */
    int last_seq;         /* last accepted seq, [0, 65535] [-] */
    int accepted;         /* packets accepted (saturates at 2^30) [-] */
    int rejected;         /* packets rejected as malformed or replayed (saturates) [-] */
    int replay_mode;      /* 1 from the first REPLAY_STATE to a RESET [-] */
    float replay_clock_s; /* t of the latest part 0: the detections' clock [s] */
    int replay_step;      /* step (low 8 bits) the stored parts belong to [-] */
    int replay_parts;     /* bit mask of the parts stored for replay_step [-] */
    float replay[24];     /* the replay vector (SY_REPLAY_VALUES, layout above) */
    int replay_ready;     /* 1: a REPLAY_STEP waits for sy_protocol_replay_input [-] */
    sy_msg_replay_step_t replay_pending; /* that step and its flags */
} sy_protocol_state_t;

/* Fresh state: the next packet's seq is accepted whatever it is. */
sy_status_t sy_protocol_state_init(sy_protocol_state_t *state);
/* Parse one packet (rules above). SY_OK, SY_ERR_NULL, SY_ERR_PROTOCOL; out is
 * untouched on error. Pure: no state. */
sy_status_t sy_protocol_decode(const uint8_t *buf, int len, sy_message_t *out);
/* Serialise msg (any type; msg->version is ignored, SY_PROTOCOL_VERSION is
 * written) into buf[0 .. cap). *len receives the packet length. SY_ERR_NULL,
 * SY_ERR_NONFINITE, SY_ERR_RANGE (a field outside its encoding),
 * SY_ERR_PROTOCOL (unknown type), SY_ERR_COUNT (cap too small, or the packet
 * would exceed SY_APPCHANNEL_MTU); buf and *len untouched on error. */
sy_status_t sy_protocol_encode(const sy_message_t *msg, uint8_t *buf, int cap, int *len);
/* Apply a decoded host -> app message at app time t_s [s] (replay rule
 * above). DETECTION: sy_tracks_update with the detection stamped
 * max(0, t_s - age_s); CLEAR/RESET: sy_tracks_clear; REMOVE:
 * sy_tracks_remove; PING: nothing. Returns the table's status, or
 * SY_ERR_PROTOCOL (replay, wrong direction, malformed message) with state
 * and table unchanged, or SY_ERR_NULL / SY_ERR_NONFINITE (t_s). */
sy_status_t sy_protocol_apply(sy_protocol_state_t *state, const sy_message_t *msg,
                              sy_tracks_t *tracks, float t_s);
/* Decode + apply one received packet and fill the ACK to send back (ack may
 * be NULL). reply_seq is the app's own sequence number for the ACK header.
 * Returns what sy_protocol_apply (or sy_protocol_decode) returned; the ACK
 * carries the same status. */
sy_status_t sy_protocol_handle(sy_protocol_state_t *state, const uint8_t *buf, int len,
                               sy_tracks_t *tracks, float t_s, int reply_seq, sy_message_t *ack);
/* Take the pending replay step (the controller's side): fill *in from the
 * replay vector (has_yaw_d from the step's flag, yaw 0 otherwise) with the
 * tracks predicted to its t into in->obstacles, copy the step and its flags
 * to *step, and clear the pending flag. SY_ERR_COUNT when no step is pending
 * (nothing touched); SY_ERR_NULL; otherwise what sy_tracks_predict returned
 * (the step is taken either way). */
sy_status_t sy_protocol_replay_input(sy_protocol_state_t *state, const sy_tracks_t *tracks,
                                     sy_controller_input_t *in, sy_msg_replay_step_t *step);
/* SY_CDEF_END */

#endif /* SAFEYAW_PROTOCOL_H */
