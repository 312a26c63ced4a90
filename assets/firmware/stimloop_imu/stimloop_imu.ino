// StimLoop joint sensor: Arduino Nano 33 BLE Sense (LSM9DS1). Two modes, chosen by the host:
// - elbow (the power-up default, command 'e'): strapped to the forearm, the elbow angle;
// - crank (command 'k', FES cycling): on the bike's crank arm, the crank angle and cadence; or,
//   in the encoder build (CRANK_ENCODER_CPR non-zero), from a quadrature encoder on the crank.
//
// Streams the 12-byte StimLoop packet at 100 Hz over USB serial, 115200 8N1 (layout in
// src/hw/imu.rs and docs/SENSOR.md):
//   A5 5A | seq | angle | rate | ms u16 | flags | CRC-16/CCITT-FALSE of bytes 2..=9
// elbow: angle i16 0.01 deg in [-180, 180), rate i16 0.1 deg/s, CRANK clear.
// crank: angle u16 0.01 deg in 0..=35999, forward from the right pedal's top dead centre (right
//        crank arm up); rate i16 0.1 deg/s, positive pedalling forward (1 rpm = 6 deg/s); CRANK
//        set, and ENCODER when the angle comes from the encoder.
// Flags: 1 CALIBRATED, 2 GYRO_SATURATED, 4 ACCEL_DISTURBED, 8 SENSOR_FAULT (angle and rate 0),
// 16 CRANK, 32 ENCODER.
//
// Commands, one byte from the host: 'e' elbow mode, 'k' crank mode; either clears the
// calibration (even when already in that mode), so the host calibrates after choosing one.
// 'z' sets the zero and CALIBRATED, 'f' the second mark (below), 'c' clears. Stored in RAM only:
// calibrate at every session start. Until 'z' has been received, CALIBRATED is clear and the
// host refuses to stimulate.
//
// Elbow mode: a complementary filter (gyro integrated, pulled towards the accelerometer's tilt
// with a 0.5 s time constant) estimates the forearm's inclination in the sagittal plane, which
// is the elbow angle while the upper arm hangs vertically (the vertical-arm task). Mounting:
// board flat on the dorsal forearm, USB connector towards the wrist. 'z' with the elbow fully
// extended (0 deg), 'f' with the elbow at a known 90 deg (sets the scale and sign).
//
// Crank mode from the IMU: board flat on the crank arm close to the spindle, its z axis along
// the axle, its x axis along the arm pointing away from the axle, its centre MOUNT_RADIUS_M
// from the axle. The gyro's z rate is the cadence. The same filter runs on the crank arm's
// inclination, from gravity in the board's x-y plane once the centripetal (omega^2 r) and
// tangential (alpha r) accelerations of the turning board are subtracted. 'z' with the right
// crank arm pointing straight up (top dead centre), 'f' after turning the crank forward a
// quarter turn (right crank arm forward, horizontal): sets the sign only, as a revolution is
// 360 deg by construction.
//
// Crank mode from the encoder (CRANK_ENCODER_CPR counts per crank revolution after x4
// decoding, A on D2, B on D3): the angle is the count relative to the count stored by 'z', the
// rate the count's change over the last 100 ms. Never degraded. An edge the interrupt missed
// (both channels changed at once) moves the count against the zero by an unknown amount, so it
// clears the calibration: the host stops, and the clinician sets the zero again. Elbow mode
// still reads the IMU.
//
// Faults: the sensor never goes silent on purpose. When it cannot measure it keeps sending
// packets, angle 0 and rate 0, with FLAG_SENSOR_FAULT (and CRANK in crank mode), so the host
// can say why it stops:
// - IMU.begin() failed (retried every second; packets go on meanwhile);
// - a read failed (readAcceleration/readGyroscope returned 0: an I2C error);
// - no new accelerometer and gyroscope data for MISSING_FAULT_PERIODS periods in a row (the
//   LSM9DS1 runs at 119 Hz, so a live chip has new data in every 10 ms period);
// - a reading or a computed value is NaN or infinite.
// After a fault the filter restarts from the accelerometer's inclination (never from a stale or
// NaN state), at the first reading with the accelerometer undisturbed; until then the flag
// stays. 'z' and 'f' are ignored while in fault (there is no valid inclination to take), and
// after a mode change until the first measurement in the new mode.
//
// Angles live on a circle: atan2 jumps from +180 to -180 deg. The filter blends the difference
// between the accelerometer's inclination and its own estimate wrapped into [-180, 180), and the
// reported angle is wrapped (elbow into [-180, 180), crank into [0, 360)), so a mounting near
// the boundary, or a crank turning through its zero, never produces a 360 deg jump.

#include <Arduino_LSM9DS1.h>
#include <math.h>

// Crank mode: distance from the crank axle's centre line to the centre of the board, m
// (measure it on the mounted board). Scales the centripetal and tangential acceleration that
// the turning board feels and the filter subtracts.
#ifndef MOUNT_RADIUS_M
#define MOUNT_RADIUS_M 0.03f
#endif

// Crank mode from a quadrature encoder instead of the IMU: counts per crank revolution after
// x4 decoding (4 x the encoder's lines per turn x encoder turns per crank turn, a whole
// number). 0 = the IMU on the crank arm.
#ifndef CRANK_ENCODER_CPR
#define CRANK_ENCODER_CPR 0
#endif

static const uint8_t FLAG_CALIBRATED = 1;
static const uint8_t FLAG_GYRO_SATURATED = 2;
static const uint8_t FLAG_ACCEL_DISTURBED = 4;
static const uint8_t FLAG_SENSOR_FAULT = 8;
static const uint8_t FLAG_CRANK = 16;
static const uint8_t FLAG_ENCODER = 32;

static const unsigned long PERIOD_US = 10000;  // 100 Hz
static const float DT_S = PERIOD_US * 1e-6f;
static const float FILTER_TAU_S = 0.5f;        // complementary filter time constant
static const float GYRO_LIMIT_DPS = 1900.0f;   // near the 2000 dps full scale
static const float GRAVITY_TOLERANCE_G = 0.15f;
static const float STANDARD_GRAVITY = 9.80665f;  // m/s^2 per g
static const float RAD_TO_DEG_F = 57.29578f;
static const float MIN_MARK_SPAN_DEG = 30.0f;  // an 'f' mark closer to the zero is ignored
static const uint8_t MISSING_FAULT_PERIODS = 5;  // 50 ms without new data is a fault
static const unsigned long BEGIN_RETRY_MS = 1000;

// All types before the first function: the Arduino builder inserts its generated function
// prototypes there, and they name these types.
enum SensorMode : uint8_t { MODE_ELBOW, MODE_CRANK };

struct ImuReading {
  float ax, ay, az;  // g, board axes
  float gx, gy, gz;  // deg/s
};

enum ImuRead : uint8_t {
  IMU_FRESH,  // new readings
  IMU_GAP,    // no new data for a short while: hold or carry on the estimate, degraded
  IMU_FAULT,  // cannot measure; need_reset is set where the filter state is lost
};

static SensorMode mode = MODE_ELBOW;  // power-up default; 'e' and 'k' switch
static float tilt_deg = 0.0f;       // filtered inclination, deg, in [-180, 180): elbow: the
                                    // forearm's; crank: the crank arm's (0 with the board's x up)
static float rate_dps = 0.0f;       // angular velocity about the elbow axis or the axle, deg/s
static float zero_deg = 0.0f;       // inclination at the zero mark
static float scale = 1.0f;          // elbow: sign and small gain corrections from the 90 deg
                                    // mark; crank: +1 or -1 from the forward mark
static bool calibrated = false;
static bool imu_ok = false;         // IMU.begin() succeeded
static bool need_reset = true;      // tilt_deg is not valid: restart from the accelerometer
static bool faulted = true;         // the last period could not measure
static uint8_t missing_periods = 0;
static unsigned long last_begin_ms = 0;
static uint8_t sequence = 0;
static unsigned long next_us = 0;

#if CRANK_ENCODER_CPR > 0
static const uint8_t ENCODER_PIN_A = 2;  // D2
static const uint8_t ENCODER_PIN_B = 3;  // D3
static const uint8_t RATE_WINDOW_PERIODS = 10;  // the rate is the count's change over 100 ms

// Written by the interrupt, read by loop() with interrupts off.
static volatile uint32_t encoder_count = 0;   // x4 count; wraps, differences are modulo 2^32
static volatile uint32_t encoder_missed = 0;  // transitions with both channels changed
static volatile uint8_t encoder_state = 0;    // the last A << 1 | B

static uint32_t count_now = 0;     // the count this period
static uint32_t zero_count = 0;    // the count at 'z'
static uint32_t missed_seen = 0;   // encoder_missed when last looked at
static uint32_t rate_window[RATE_WINDOW_PERIODS];  // the last 100 ms of counts, oldest at rate_pos
static uint8_t rate_pos = 0;

// x4 decoding: the step for (previous state << 2 | new state), state = A << 1 | B. Forward (A
// leading B) is 00 -> 10 -> 11 -> 01 -> 00. MISSED: both channels changed between two
// interrupts, so an edge was lost and the count is off by two in an unknown direction.
static const int8_t MISSED = 2;
static const int8_t QUADRATURE_STEP[16] = {
  0, -1, 1, MISSED,
  1, 0, MISSED, -1,
  -1, MISSED, 0, 1,
  MISSED, 1, -1, 0,
};

static uint8_t read_encoder_pins() {
  uint8_t a = digitalRead(ENCODER_PIN_A) == HIGH ? 2 : 0;
  uint8_t b = digitalRead(ENCODER_PIN_B) == HIGH ? 1 : 0;
  return a | b;
}

// Runs on every edge of A and of B. Interrupts of one priority do not nest, so the two
// channels' calls never interleave.
static void encoder_edge() {
  uint8_t state = read_encoder_pins();
  int8_t step = QUADRATURE_STEP[(encoder_state << 2) | state];
  if (step == MISSED) encoder_missed++;
  else if (step > 0) encoder_count++;
  else if (step < 0) encoder_count--;
  encoder_state = state;
}

// Both counters at one instant.
static void read_encoder(uint32_t &count, uint32_t &missed) {
  noInterrupts();
  count = encoder_count;
  missed = encoder_missed;
  interrupts();
}

// The rate starts from 0 (a full window of the current count) after power-up or a mode change.
static void reset_rate_window() {
  uint32_t missed;
  read_encoder(count_now, missed);
  for (uint8_t i = 0; i < RATE_WINDOW_PERIODS; i++) rate_window[i] = count_now;
  rate_pos = 0;
}

static void start_encoder() {
  // pinMode first: it creates the pin object, so digitalRead in the interrupt never allocates.
  // The mbed core's attachInterrupt re-initialises the pin with the nRF52's default pull, also
  // a pull-up.
  pinMode(ENCODER_PIN_A, INPUT_PULLUP);
  pinMode(ENCODER_PIN_B, INPUT_PULLUP);
  encoder_state = read_encoder_pins();
  attachInterrupt(digitalPinToInterrupt(ENCODER_PIN_A), encoder_edge, CHANGE);
  attachInterrupt(digitalPinToInterrupt(ENCODER_PIN_B), encoder_edge, CHANGE);
  reset_rate_window();
}
#endif

static uint16_t crc16(const uint8_t *bytes, size_t n) {
  uint16_t crc = 0xFFFF;
  for (size_t i = 0; i < n; i++) {
    crc ^= (uint16_t)bytes[i] << 8;
    for (int b = 0; b < 8; b++) crc = (crc & 0x8000) ? (crc << 1) ^ 0x1021 : crc << 1;
  }
  return crc;
}

static void put_u16(uint8_t *p, uint16_t v) { p[0] = v & 0xFF; p[1] = v >> 8; }

static void put_i16(uint8_t *p, int16_t v) { put_u16(p, (uint16_t)v); }

static int16_t saturate(float v) {
  if (v > 32767.0f) return 32767;
  if (v < -32768.0f) return -32768;
  return (int16_t)lroundf(v);
}

// Into [-180, 180). fmodf keeps the sign of its argument; rounding can land on 360 exactly.
static float wrap180(float deg) {
  float w = fmodf(deg + 180.0f, 360.0f);
  if (w < 0.0f) w += 360.0f;
  if (w >= 360.0f) w -= 360.0f;
  return w - 180.0f;
}

// Into [0, 360), for the same reasons.
static float wrap360(float deg) {
  float w = fmodf(deg, 360.0f);
  if (w < 0.0f) w += 360.0f;
  if (w >= 360.0f) w -= 360.0f;
  return w;
}

// The crank angle's field, 0.01 deg in 0..=35999: wrapped after rounding, as 359.996 deg
// rounds to 36000, which is 0.
static uint16_t crank_centideg(float deg) {
  long c = lroundf(deg * 100.0f) % 36000L;
  if (c < 0) c += 36000L;
  return (uint16_t)c;
}

static uint8_t mode_flags() {
  if (mode == MODE_ELBOW) return 0;
  return CRANK_ENCODER_CPR > 0 ? (FLAG_CRANK | FLAG_ENCODER) : FLAG_CRANK;
}

static void clear_calibration() {
  calibrated = false;
  zero_deg = 0.0f;
  scale = 1.0f;
#if CRANK_ENCODER_CPR > 0
  zero_count = 0;
#endif
}

// Another joint: the calibration and the filter start over, and 'z' waits for a measurement
// in the new mode (a "kz" in one read must not take the zero from the elbow's tilt).
static void set_mode(SensorMode m) {
  mode = m;
  clear_calibration();
  need_reset = true;
  faulted = true;
#if CRANK_ENCODER_CPR > 0
  reset_rate_window();
#endif
}

// The joint's angle from the zero, before the scale: elbow in [-180, 180), crank in [0, 360).
static float from_zero_deg() {
  if (mode == MODE_ELBOW) return wrap180(tilt_deg - zero_deg);
#if CRANK_ENCODER_CPR > 0
  int32_t rel = (int32_t)(count_now - zero_count) % (int32_t)CRANK_ENCODER_CPR;
  if (rel < 0) rel += CRANK_ENCODER_CPR;
  return rel * (360.0f / CRANK_ENCODER_CPR);
#else
  return wrap360(tilt_deg - zero_deg);
#endif
}

static void set_zero() {
#if CRANK_ENCODER_CPR > 0
  if (mode == MODE_CRANK) {
    zero_count = count_now;
    return;
  }
#endif
  zero_deg = tilt_deg;
}

static void handle_command(int c) {
  if (c == 'e') { set_mode(MODE_ELBOW); return; }
  if (c == 'k') { set_mode(MODE_CRANK); return; }
  if (c == 'c') { clear_calibration(); return; }
  if (faulted) return;  // no valid inclination to take a mark from
  if (c == 'z') { set_zero(); calibrated = true; }
  if (c == 'f' && calibrated) {
    float span = wrap180(from_zero_deg());
    if (fabsf(span) < MIN_MARK_SPAN_DEG) return;
    // The crank's mark fixes only the direction: a quarter turn is 90 deg by construction.
    if (mode == MODE_CRANK) scale = span > 0.0f ? 1.0f : -1.0f;
    else scale = 90.0f / span;
  }
}

static ImuRead read_imu(ImuReading &r) {
  if (!imu_ok) {
    unsigned long now_ms = millis();
    if (now_ms - last_begin_ms < BEGIN_RETRY_MS) return IMU_FAULT;
    last_begin_ms = now_ms;
    imu_ok = IMU.begin();
    need_reset = true;
    if (!imu_ok) return IMU_FAULT;
  }
  if (!(IMU.accelerationAvailable() && IMU.gyroscopeAvailable())) {
    if (missing_periods < 255) missing_periods++;
    if (missing_periods >= MISSING_FAULT_PERIODS) {
      need_reset = true;
      return IMU_FAULT;
    }
    return IMU_GAP;
  }
  missing_periods = 0;
  // Both reads, even if the first fails, so the chip's data-ready state stays in step.
  int read_a = IMU.readAcceleration(r.ax, r.ay, r.az);
  int read_g = IMU.readGyroscope(r.gx, r.gy, r.gz);
  if (!read_a || !read_g) {
    need_reset = true;  // the library returns 0 (and NaNs) on an I2C error
    return IMU_FAULT;
  }
  if (!(isfinite(r.ax) && isfinite(r.ay) && isfinite(r.az) && isfinite(r.gx) && isfinite(r.gy) &&
        isfinite(r.gz))) {
    need_reset = true;
    return IMU_FAULT;
  }
  return IMU_FRESH;
}

// One complementary-filter step of tilt_deg from rate_dps and the accelerometer's inclination.
// Returns false when there is no valid estimate this period.
static bool fuse(float accel_deg, bool disturbed) {
  if (need_reset) {
    // Restart only from an undisturbed inclination: a hard acceleration would start it wrong.
    if (disturbed) return false;
    tilt_deg = accel_deg;
    need_reset = false;
    return true;
  }
  float predicted = wrap180(tilt_deg + rate_dps * DT_S);
  if (disturbed) {
    // Accelerating hard: trust the gyro alone for this sample.
    tilt_deg = predicted;
  } else {
    // gyro_weight * predicted + (1 - gyro_weight) * accel_deg, on the circle.
    float gyro_weight = FILTER_TAU_S / (FILTER_TAU_S + DT_S);
    tilt_deg = wrap180(predicted + (1.0f - gyro_weight) * wrap180(accel_deg - predicted));
  }
  if (!isfinite(tilt_deg)) {
    need_reset = true;
    return false;
  }
  return true;
}

// Each measure_* fills tilt_deg (or count_now) and rate_dps for this period. Returns false when
// the sensor cannot measure (the packet then carries FLAG_SENSOR_FAULT); may add degraded flags.

static bool measure_elbow(uint8_t &flags) {
  ImuReading r;
  ImuRead got = read_imu(r);
  if (got == IMU_FAULT) return false;
  if (got == IMU_GAP) {
    // A short gap: hold the estimate for this period, flagged as degraded.
    flags |= FLAG_ACCEL_DISTURBED;
    return !need_reset;
  }
  // Sagittal-plane inclination from gravity (x along the forearm, z out of the board).
  float accel_deg = atan2f(-r.ax, r.az) * RAD_TO_DEG_F;
  float g = sqrtf(r.ax * r.ax + r.ay * r.ay + r.az * r.az);
  if (!(isfinite(accel_deg) && isfinite(g))) {
    need_reset = true;
    return false;
  }
  bool disturbed = fabsf(g - 1.0f) > GRAVITY_TOLERANCE_G;
  if (disturbed) flags |= FLAG_ACCEL_DISTURBED;
  if (fabsf(r.gy) > GYRO_LIMIT_DPS) flags |= FLAG_GYRO_SATURATED;
  rate_dps = r.gy;
  return fuse(accel_deg, disturbed);
}

#if CRANK_ENCODER_CPR > 0
static bool measure_crank(uint8_t &flags) {
  (void)flags;  // a count is exact or missed, never degraded
  uint32_t missed;
  read_encoder(count_now, missed);
  if (missed != missed_seen) {
    // A lost edge moved the count against the zero: the zero is no longer known.
    missed_seen = missed;
    clear_calibration();
  }
  uint32_t oldest = rate_window[rate_pos];  // RATE_WINDOW_PERIODS periods ago
  rate_window[rate_pos] = count_now;
  rate_pos = (rate_pos + 1) % RATE_WINDOW_PERIODS;
  float window_s = RATE_WINDOW_PERIODS * DT_S;
  rate_dps = (int32_t)(count_now - oldest) * (360.0f / CRANK_ENCODER_CPR) / window_s;
  return true;
}
#else
static float prev_rate_dps = 0.0f;  // the last fresh gyro rate, for the angular acceleration
static bool prev_rate_valid = false;

static bool measure_crank(uint8_t &flags) {
  ImuReading r;
  ImuRead got = read_imu(r);
  if (got != IMU_FRESH) prev_rate_valid = false;  // no rate change across a gap
  if (got == IMU_FAULT) return false;
  if (got == IMU_GAP) {
    // A short gap: the crank keeps turning, so carry the estimate on at the last rate.
    flags |= FLAG_ACCEL_DISTURBED;
    if (need_reset) return false;
    tilt_deg = wrap180(tilt_deg + rate_dps * DT_S);
    return true;
  }
  rate_dps = r.gz;
  // The board turns with the crank at MOUNT_RADIUS_M from the axle: besides gravity its
  // accelerometer feels the centripetal omega^2 r (towards the axle, -x) and the tangential
  // alpha r (+y for alpha about +z). Subtract both to keep gravity alone.
  float omega = rate_dps / RAD_TO_DEG_F;  // rad/s
  float alpha = prev_rate_valid ? (rate_dps - prev_rate_dps) / RAD_TO_DEG_F / DT_S : 0.0f;
  prev_rate_dps = rate_dps;
  prev_rate_valid = true;
  float up_x = r.ax + omega * omega * MOUNT_RADIUS_M / STANDARD_GRAVITY;
  float up_y = r.ay - alpha * MOUNT_RADIUS_M / STANDARD_GRAVITY;
  // Turned by theta about +z from x-up, the board sees "up" at (cos theta, -sin theta) in its
  // x-y plane: theta grows with the gyro's z rate.
  float accel_deg = atan2f(-up_y, up_x) * RAD_TO_DEG_F;
  float g = sqrtf(up_x * up_x + up_y * up_y);
  if (!(isfinite(accel_deg) && isfinite(g))) {
    need_reset = true;
    return false;
  }
  bool disturbed = fabsf(g - 1.0f) > GRAVITY_TOLERANCE_G;
  if (disturbed) flags |= FLAG_ACCEL_DISTURBED;
  if (fabsf(r.gz) > GYRO_LIMIT_DPS) flags |= FLAG_GYRO_SATURATED;
  return fuse(accel_deg, disturbed);
}
#endif

static bool measure(uint8_t &flags) {
  return mode == MODE_CRANK ? measure_crank(flags) : measure_elbow(flags);
}

static void send_packet(float angle_deg, float velocity_dps, uint8_t flags) {
  uint8_t p[12];
  p[0] = 0xA5;
  p[1] = 0x5A;
  p[2] = sequence++;
  if (flags & FLAG_CRANK) put_u16(&p[3], crank_centideg(angle_deg));
  else put_i16(&p[3], saturate(angle_deg * 100.0f));
  put_i16(&p[5], saturate(velocity_dps * 10.0f));
  put_u16(&p[7], (uint16_t)(millis() & 0xFFFF));
  p[9] = flags;
  put_u16(&p[10], crc16(&p[2], 8));
  Serial.write(p, sizeof p);
}

void setup() {
  Serial.begin(115200);
#if CRANK_ENCODER_CPR > 0
  start_encoder();
#endif
  // A failed start is not fatal: loop() sends fault packets and retries every second.
  imu_ok = IMU.begin();
  last_begin_ms = millis();
  next_us = micros();
}

void loop() {
  while (Serial.available() > 0) handle_command(Serial.read());
  unsigned long now_us = micros();
  if ((long)(now_us - next_us) < 0) return;
  next_us += PERIOD_US;
  // Far behind (a slow IMU.begin() retry): restart the schedule rather than send a burst.
  if ((long)(now_us - next_us) > (long)(5 * PERIOD_US)) next_us = now_us + PERIOD_US;

  uint8_t flags = mode_flags();
  bool ok = measure(flags);
  float angle_deg = 0.0f;
  float velocity_dps = 0.0f;
  if (ok) {
    // The difference is wrapped (a zero near the boundary), then the scaled angle.
    float offset = from_zero_deg();
    angle_deg = mode == MODE_CRANK ? wrap360(offset * scale) : wrap180(offset * scale);
    velocity_dps = rate_dps * scale;
    ok = isfinite(angle_deg) && isfinite(velocity_dps);
    if (!ok) need_reset = true;
  }
  faulted = !ok;
  if (!ok) {
    angle_deg = 0.0f;
    velocity_dps = 0.0f;
    flags |= FLAG_SENSOR_FAULT;
  }
  if (calibrated) flags |= FLAG_CALIBRATED;
  send_packet(angle_deg, velocity_dps, flags);
}
