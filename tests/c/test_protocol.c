/* C unit tests of the track table and the app-channel protocol (no Python). */
#include <string.h>

#include "check.h"
#include "safeyaw/protocol.h"
#include "safeyaw/tracks.h"

static sy_tracks_t tracks, before;
static sy_obstacle_set_t set;

static int encode_detection(int seq, int id, float x, float vx, int has_v, float age, uint8_t *buf)
{
    sy_message_t m;
    int len = -1;
    memset(&m, 0, sizeof m);
    m.type = SY_MSG_DETECTION;
    m.seq = seq;
    m.detection.id = id;
    m.detection.position_m[0] = x;
    m.detection.position_m[1] = 1.0f;
    m.detection.velocity_m_s[0] = vx;
    m.detection.has_velocity = has_v;
    m.detection.radius_m = 0.1f;
    m.detection.age_s = age;
    CHECK(sy_protocol_encode(&m, buf, SY_APPCHANNEL_MTU, &len) == SY_OK);
    return len;
}

static void test_tracks(void)
{
    sy_tracks_params_t p = sy_tracks_params_default();
    sy_detection_t d;
    int i;
    CHECK(sy_tracks_init(&tracks, &p) == SY_OK);
    memset(&d, 0, sizeof d);
    d.id = 9;
    d.radius_m = 0.1f;
    /* constant velocity 2 m/s along x, sampled every 0.1 s: two-point start, then exact */
    for (i = 0; i < 10; ++i) {
        d.t_s = 0.1f * (float)i;
        d.position_m[0] = 2.0f * d.t_s;
        CHECK(sy_tracks_update(&tracks, &d, d.t_s) == SY_OK);
    }
    CHECK(sy_tracks_predict(&tracks, 1.4f, &set) == SY_OK);
    CHECK(set.count == 1 && set.id[0] == 9);
    CHECK_NEAR(set.velocity_m_s[0][0], 2.0f, 1e-4);
    CHECK_NEAR(set.position_m[0][0], 2.8f, 1e-4);
    CHECK_NEAR(set.tau_s[0], 0.5f, 1e-6);
    CHECK(sy_tracks_predict(&tracks, 2.0f, &set) == SY_OK && set.count == 0); /* timeout */
    /* rejects leave the table unchanged */
    memcpy(&before, &tracks, sizeof tracks);
    d.t_s = 0.5f; /* older than the last sighting */
    CHECK(sy_tracks_update(&tracks, &d, 0.95f) == SY_ERR_RANGE);
    d.t_s = 0.95f;
    d.position_m[2] = NAN;
    CHECK(sy_tracks_update(&tracks, &d, 0.95f) == SY_ERR_NONFINITE);
    CHECK(memcmp(&before, &tracks, sizeof tracks) == 0);
    CHECK(sy_tracks_check(&tracks) == 1);
}

static void test_protocol(void)
{
    sy_tracks_params_t p = sy_tracks_params_default();
    sy_protocol_state_t st;
    sy_message_t ack, dec;
    uint8_t buf[SY_APPCHANNEL_MTU];
    int len, n;
    CHECK(sy_tracks_init(&tracks, &p) == SY_OK);
    CHECK(sy_protocol_state_init(&st) == SY_OK);
    len = encode_detection(65535, 3, 1.5f, -0.25f, 1, 0.01f, buf);
    CHECK(len == SY_PROTOCOL_LEN_DETECTION);
    CHECK(buf[0] == SY_PROTOCOL_VERSION && buf[1] == SY_MSG_DETECTION && buf[2] == 0xFF);
    CHECK(sy_protocol_handle(&st, buf, len, &tracks, 1.0f, 0, &ack) == SY_OK);
    CHECK(tracks.count == 1 && ack.ack.acked_seq == 65535 && ack.ack.track_count == 1);
    CHECK_NEAR(tracks.track[0].last_seen_s, 0.99f, 1e-6);
    CHECK_NEAR(tracks.track[0].velocity_m_s[0], -0.25f, 1e-7);
    /* duplicate (replay), then seq 0 after 65535 (wraparound) */
    memcpy(&before, &tracks, sizeof tracks);
    CHECK(sy_protocol_handle(&st, buf, len, &tracks, 1.01f, 1, &ack) == SY_ERR_PROTOCOL);
    CHECK(memcmp(&before, &tracks, sizeof tracks) == 0 && ack.ack.status == SY_ERR_PROTOCOL);
    len = encode_detection(0, 4, 2.0f, 0.0f, 0, 0.0f, buf);
    CHECK(sy_protocol_handle(&st, buf, len, &tracks, 1.02f, 2, &ack) == SY_OK);
    CHECK(tracks.count == 2 && st.last_seq == 0);
    /* truncated at every length and oversized */
    memcpy(&before, &tracks, sizeof tracks);
    buf[1] = SY_MSG_DETECTION;
    for (n = 0; n < len; ++n) {
        CHECK(sy_protocol_decode(buf, n, &dec) == SY_ERR_PROTOCOL);
    }
    CHECK(sy_protocol_decode(buf, SY_APPCHANNEL_MTU, &dec) == SY_ERR_PROTOCOL);
    buf[0] = 2;
    CHECK(sy_protocol_decode(buf, len, &dec) == SY_ERR_PROTOCOL);
    CHECK(memcmp(&before, &tracks, sizeof tracks) == 0);
    /* an ACK fits and decodes back */
    CHECK(sy_protocol_encode(&ack, buf, SY_APPCHANNEL_MTU, &len) == SY_OK);
    CHECK(len == SY_PROTOCOL_LEN_ACK && sy_protocol_decode(buf, len, &dec) == SY_OK);
    CHECK(dec.ack.track_count == 2 && dec.seq == 2);
    CHECK(sy_protocol_encode(&ack, buf, SY_PROTOCOL_LEN_ACK - 1, &len) == SY_ERR_COUNT);
}

int main(void)
{
    test_tracks();
    test_protocol();
    return check_report("test_protocol");
}
