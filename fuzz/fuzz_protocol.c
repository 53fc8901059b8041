/* libFuzzer target: app-channel packets -> sy_protocol_handle -> track table.
 *
 * Build and run (from the repository root; clang 14):
 *   mkdir -p fuzz/build && clang -std=c99 -g -O1 -fsanitize=fuzzer,address,undefined \
 *       -fno-sanitize-recover=all -Ifirmware/core/include -Ifirmware/core/src \
 *       fuzz/fuzz_protocol.c $(find firmware/core/src -name '*.c') -lm -o fuzz/build/fuzz_protocol
 *   fuzz/build/fuzz_protocol -max_total_time=60 -max_len=512 CORPUS_DIR
 *
 * Input: a sequence of records, each [u8 n][u8 dt][n bytes], n = byte % 41 (so
 * empty, truncated, valid-length and oversized packets up to 40 bytes all
 * occur). dt advances the app clock by dt * 4 ms (so tracks expire); a record
 * with dt = 255 also calls sy_tracks_predict. Invariants, checked after every
 * packet (abort on violation):
 *  - the table passes sy_tracks_check (finite values, count within capacity,
 *    unique ids, bounds) and its count is in [0, SY_MAX_OBSTACLES];
 *  - a rejected packet (status < 0) leaves the table byte-identical, and a
 *    SY_ERR_PROTOCOL one also leaves the replay state (synced, last_seq);
 *  - the ACK is always encodable and decodes to itself;
 *  - a packet that decodes re-encodes to the same bytes;
 *  - a prediction is finite, within capacity, with tau >= 0.
 */
#include <math.h>
#include <stddef.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include "fuzz_input.h"
#include "safeyaw/protocol.h"
#include "safeyaw/status.h"
#include "safeyaw/tracks.h"

static sy_tracks_t g_tracks;
static sy_tracks_t g_before;
static sy_obstacle_set_t g_set;

static void fuzz_check_prediction(float t_s)
{
    int i, k;
    sy_status_t st = sy_tracks_predict(&g_tracks, t_s, &g_set);
    FUZZ_CHECK(st == SY_OK || st == SY_CLAMPED);
    FUZZ_CHECK(g_set.count >= 0 && g_set.count <= SY_MAX_OBSTACLES);
    FUZZ_CHECK(g_set.count <= g_tracks.count);
    for (i = 0; i < g_set.count; ++i) {
        for (k = 0; k < 3; ++k) {
            FUZZ_CHECK(isfinite(g_set.position_m[i][k]));
            FUZZ_CHECK(isfinite(g_set.velocity_m_s[i][k]));
            FUZZ_CHECK(isfinite(g_set.accel_m_s2[i][k]));
        }
        FUZZ_CHECK(isfinite(g_set.radius_m[i]) && g_set.radius_m[i] >= 0.0f);
        FUZZ_CHECK(isfinite(g_set.tau_s[i]) && g_set.tau_s[i] >= 0.0f);
        FUZZ_CHECK(g_set.tau_s[i] <= g_tracks.params.timeout_s);
    }
}

static void fuzz_check_reencode(const uint8_t *pkt, int n)
{
    sy_message_t m;
    uint8_t buf[SY_APPCHANNEL_MTU];
    int len = -1;
    if (sy_protocol_decode(pkt, n, &m) != SY_OK) {
        return;
    }
    FUZZ_CHECK(sy_protocol_encode(&m, buf, (int)sizeof buf, &len) == SY_OK);
    FUZZ_CHECK(len == n && memcmp(buf, pkt, (size_t)n) == 0);
}

static void fuzz_check_ack(const sy_message_t *ack)
{
    sy_message_t back;
    uint8_t buf[SY_APPCHANNEL_MTU];
    int len = -1;
    FUZZ_CHECK(sy_protocol_encode(ack, buf, (int)sizeof buf, &len) == SY_OK);
    FUZZ_CHECK(len == SY_PROTOCOL_LEN_ACK);
    FUZZ_CHECK(sy_protocol_decode(buf, len, &back) == SY_OK);
    FUZZ_CHECK(back.type == SY_MSG_ACK && back.seq == ack->seq);
    FUZZ_CHECK(back.ack.acked_seq == ack->ack.acked_seq && back.ack.status == ack->ack.status);
    FUZZ_CHECK(back.ack.last_seq == ack->ack.last_seq &&
               back.ack.track_count == ack->ack.track_count);
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    sy_tracks_params_t params = sy_tracks_params_default();
    sy_protocol_state_t state;
    uint8_t pkt[40];
    size_t pos = 0;
    float t_s = 0.0f;
    int reply_seq = 0;

    FUZZ_CHECK(sy_tracks_init(&g_tracks, &params) == SY_OK);
    FUZZ_CHECK(sy_protocol_state_init(&state) == SY_OK);
    while (pos + 2 <= size) {
        int n = data[pos] % 41;
        int dt = data[pos + 1];
        int synced = state.synced, last_seq = state.last_seq;
        sy_message_t ack;
        sy_status_t st;
        pos += 2;
        if ((size_t)n > size - pos) {
            n = (int)(size - pos);
        }
        memcpy(pkt, data + pos, (size_t)n); /* exact-size copy: ASan sees overreads */
        pos += (size_t)n;
        t_s += (float)dt * 0.004f;

        memcpy(&g_before, &g_tracks, sizeof g_tracks);
        st = sy_protocol_handle(&state, pkt, n, &g_tracks, t_s, reply_seq, &ack);
        reply_seq = (reply_seq + 1) & 0xFFFF;

        FUZZ_CHECK(sy_tracks_check(&g_tracks));
        FUZZ_CHECK(g_tracks.count >= 0 && g_tracks.count <= SY_MAX_OBSTACLES);
        if (st < 0) {
            FUZZ_CHECK(memcmp(&g_before, &g_tracks, sizeof g_tracks) == 0);
        }
        if (st == SY_ERR_PROTOCOL) {
            FUZZ_CHECK(state.synced == synced && state.last_seq == last_seq);
        } else {
            FUZZ_CHECK(state.synced == 1);
        }
        FUZZ_CHECK(ack.ack.status == (int)st);
        fuzz_check_ack(&ack);
        fuzz_check_reencode(pkt, n);
        if (dt == 255) {
            fuzz_check_prediction(t_s);
        }
    }
    fuzz_check_prediction(t_s);
    return 0;
}
