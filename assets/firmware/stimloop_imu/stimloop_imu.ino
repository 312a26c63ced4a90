// StimLoop elbow-angle sensor: Arduino Nano 33 BLE Sense (LSM9DS1), strapped to the forearm.
//
// Estimates the elbow angle and angular velocity at 100 Hz with a complementary filter (gyro
// integrated, pulled towards the accelerometer's tilt with a 0.5 s time constant) and streams the
// 12-byte StimLoop packet over USB serial (layout in src/hw/imu.rs and docs/SENSOR.md):
//   A5 5A | seq | angle i16 0.01 deg | velocity i16 0.1 deg/s | ms u16 | flags | CRC-16/CCITT-FALSE
//
// Mounting: board flat on the dorsal forearm, USB connector towards the wrist, upper arm vertical
// and still (the vertical-arm task). The angle is the forearm's inclination in the sagittal plane,
// which is the elbow angle while the upper arm hangs vertically.
// Calibration, one byte from the host: 'z' with the elbow fully extended (sets 0 deg), 'f' with the
// elbow at a known 90 deg (sets the scale and sign), 'c' clears. Stored in RAM only: calibrate
// at every session start. Until 'z' has been received, the CALIBRATED flag is clear and the host
// refuses to stimulate.
//
// Faults: the sensor never goes silent on purpose. When it cannot measure it keeps sending
// packets, angle 0 and velocity 0, with FLAG_SENSOR_FAULT, so the host can say why it stops:
// - IMU.begin() failed (retried every second; packets go on meanwhile);
// - a read failed (readAcceleration/readGyroscope returned 0: an I2C error);
// - no new accelerometer and gyroscope data for MISSING_FAULT_PERIODS periods in a row (the
//   LSM9DS1 runs at 119 Hz, so a live chip has new data in every 10 ms period);
// - a reading or a computed value is NaN or infinite.
// After a fault the filter restarts from the accelerometer's tilt (never from a stale or NaN
// state), at the first reading with the accelerometer undisturbed; until then the flag stays.
// 'z' and 'f' are ignored while in fault (there is no valid inclination to take).
//
// Angles live on a circle: atan2 jumps from +180 to -180 deg. The filter blends the difference
// between the accelerometer's tilt and its own estimate wrapped into [-180, 180), and the
// reported angle is wrapped into [-180, 180) as well, so a mounting near the boundary never
// produces a 360 deg jump.

#include <Arduino_LSM9DS1.h>
#include <math.h>

static const uint8_t FLAG_CALIBRATED = 1;
static const uint8_t FLAG_GYRO_SATURATED = 2;
static const uint8_t FLAG_ACCEL_DISTURBED = 4;
static const uint8_t FLAG_SENSOR_FAULT = 8;

static const unsigned long PERIOD_US = 10000;  // 100 Hz
static const float DT_S = PERIOD_US * 1e-6f;
static const float FILTER_TAU_S = 0.5f;        // complementary filter time constant
static const float GYRO_LIMIT_DPS = 1900.0f;   // near the 2000 dps full scale
static const float GRAVITY_TOLERANCE_G = 0.15f;
static const float RAD_TO_DEG_F = 57.29578f;
static const float MIN_NINETY_SPAN_DEG = 30.0f;  // a 90 deg mark closer to zero is ignored
static const uint8_t MISSING_FAULT_PERIODS = 5;  // 50 ms without new data is a fault
static const unsigned long BEGIN_RETRY_MS = 1000;

static float tilt_deg = 0.0f;       // filtered inclination, deg, in [-180, 180)
static float rate_dps = 0.0f;       // angular velocity about the elbow axis, deg/s
static float zero_deg = 0.0f;       // inclination at full extension
static float scale = 1.0f;          // +1 or -1 (and small gain corrections) from the 90 deg mark
static bool calibrated = false;
static bool imu_ok = false;         // IMU.begin() succeeded
static bool need_reset = true;      // tilt_deg is not valid: restart from the accelerometer
static bool faulted = true;         // the last period could not measure
static uint8_t missing_periods = 0;
static unsigned long last_begin_ms = 0;
static uint8_t sequence = 0;
static unsigned long next_us = 0;

static uint16_t crc16(const uint8_t *bytes, size_t n) {
  uint16_t crc = 0xFFFF;
  for (size_t i = 0; i < n; i++) {
    crc ^= (uint16_t)bytes[i] << 8;
    for (int b = 0; b < 8; b++) crc = (crc & 0x8000) ? (crc << 1) ^ 0x1021 : crc << 1;
  }
  return crc;
}

static void put_i16(uint8_t *p, int16_t v) { p[0] = v & 0xFF; p[1] = (v >> 8) & 0xFF; }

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

static void handle_command(int c) {
  if (c == 'c') { calibrated = false; zero_deg = 0.0f; scale = 1.0f; }
  if (faulted) return;  // no valid inclination to take a mark from
  if (c == 'z') { zero_deg = tilt_deg; calibrated = true; }
  if (c == 'f' && calibrated) {
    float span = wrap180(tilt_deg - zero_deg);
    if (fabsf(span) >= MIN_NINETY_SPAN_DEG) scale = 90.0f / span;
  }
}

// One period's measurement into tilt_deg and rate_dps. Returns false when the sensor cannot
// measure this period (the packet then carries FLAG_SENSOR_FAULT); may add degraded flags.
static bool measure(uint8_t &flags) {
  if (!imu_ok) {
    unsigned long now_ms = millis();
    if (now_ms - last_begin_ms < BEGIN_RETRY_MS) return false;
    last_begin_ms = now_ms;
    imu_ok = IMU.begin();
    need_reset = true;
    if (!imu_ok) return false;
  }
  if (!(IMU.accelerationAvailable() && IMU.gyroscopeAvailable())) {
    if (missing_periods < 255) missing_periods++;
    if (missing_periods >= MISSING_FAULT_PERIODS) {
      need_reset = true;
      return false;
    }
    // A short gap: hold the estimate for this period, flagged as degraded.
    flags |= FLAG_ACCEL_DISTURBED;
    return !need_reset;
  }
  missing_periods = 0;
  float ax, ay, az, gx, gy, gz;
  // Both reads, even if the first fails, so the chip's data-ready state stays in step.
  int read_a = IMU.readAcceleration(ax, ay, az);
  int read_g = IMU.readGyroscope(gx, gy, gz);
  if (!read_a || !read_g) {
    need_reset = true;  // the library returns 0 (and NaNs) on an I2C error
    return false;
  }
  if (!(isfinite(ax) && isfinite(ay) && isfinite(az) && isfinite(gy))) {
    need_reset = true;
    return false;
  }
  // Sagittal-plane inclination from gravity (x along the forearm, z out of the board).
  float accel_tilt = atan2f(-ax, az) * RAD_TO_DEG_F;
  float g = sqrtf(ax * ax + ay * ay + az * az);
  if (!(isfinite(accel_tilt) && isfinite(g))) {
    need_reset = true;
    return false;
  }
  bool disturbed = fabsf(g - 1.0f) > GRAVITY_TOLERANCE_G;
  if (disturbed) flags |= FLAG_ACCEL_DISTURBED;
  if (fabsf(gy) > GYRO_LIMIT_DPS) flags |= FLAG_GYRO_SATURATED;
  rate_dps = gy;
  if (need_reset) {
    // Restart only from an undisturbed tilt: a hard acceleration would start the filter wrong.
    if (disturbed) return false;
    tilt_deg = accel_tilt;
    need_reset = false;
    return true;
  }
  float predicted = wrap180(tilt_deg + rate_dps * DT_S);
  if (disturbed) {
    // Accelerating hard: trust the gyro alone for this sample.
    tilt_deg = predicted;
  } else {
    // alpha * predicted + (1 - alpha) * accel_tilt, on the circle.
    float alpha = FILTER_TAU_S / (FILTER_TAU_S + DT_S);
    tilt_deg = wrap180(predicted + (1.0f - alpha) * wrap180(accel_tilt - predicted));
  }
  if (!isfinite(tilt_deg)) {
    need_reset = true;
    return false;
  }
  return true;
}

static void send_packet(float angle_deg, float velocity_dps, uint8_t flags) {
  uint8_t p[12];
  p[0] = 0xA5;
  p[1] = 0x5A;
  p[2] = sequence++;
  put_i16(&p[3], saturate(angle_deg * 100.0f));
  put_i16(&p[5], saturate(velocity_dps * 10.0f));
  uint16_t ms = (uint16_t)(millis() & 0xFFFF);
  p[7] = ms & 0xFF;
  p[8] = ms >> 8;
  p[9] = flags;
  uint16_t crc = crc16(&p[2], 8);
  p[10] = crc & 0xFF;
  p[11] = crc >> 8;
  Serial.write(p, sizeof p);
}

void setup() {
  Serial.begin(115200);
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

  uint8_t flags = 0;
  bool ok = measure(flags);
  float angle_deg = 0.0f;
  float velocity_dps = 0.0f;
  if (ok) {
    // Wrap the difference (a zero near the boundary), then the scaled angle.
    angle_deg = wrap180(wrap180(tilt_deg - zero_deg) * scale);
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
