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

#include <Arduino_LSM9DS1.h>

static const uint8_t FLAG_CALIBRATED = 1;
static const uint8_t FLAG_GYRO_SATURATED = 2;
static const uint8_t FLAG_ACCEL_DISTURBED = 4;

static const unsigned long PERIOD_US = 10000;  // 100 Hz
static const float FILTER_TAU_S = 0.5f;        // complementary filter time constant
static const float GYRO_LIMIT_DPS = 1900.0f;   // near the 2000 dps full scale
static const float GRAVITY_TOLERANCE_G = 0.15f;

static float tilt_deg = 0.0f;       // filtered inclination, deg
static float rate_dps = 0.0f;       // angular velocity about the elbow axis, deg/s
static float zero_deg = 0.0f;       // inclination at full extension
static float scale = 1.0f;          // +1 or -1 (and small gain corrections) from the 90 deg mark
static bool calibrated = false;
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

static void handle_command(int c) {
  if (c == 'z') { zero_deg = tilt_deg; calibrated = true; }
  if (c == 'f' && calibrated) {
    float span = tilt_deg - zero_deg;
    if (fabsf(span) > 30.0f) scale = 90.0f / span;  // refuses a mark too close to zero
  }
  if (c == 'c') { calibrated = false; zero_deg = 0.0f; scale = 1.0f; }
}

void setup() {
  Serial.begin(115200);
  if (!IMU.begin()) {
    while (true) { delay(1000); }  // no packets: the host's watchdog reports a silent sensor
  }
  next_us = micros();
}

void loop() {
  while (Serial.available() > 0) handle_command(Serial.read());
  if ((long)(micros() - next_us) < 0) return;
  next_us += PERIOD_US;

  uint8_t flags = calibrated ? FLAG_CALIBRATED : 0;
  float ax, ay, az, gx, gy, gz;
  if (IMU.accelerationAvailable() && IMU.gyroscopeAvailable()) {
    IMU.readAcceleration(ax, ay, az);
    IMU.readGyroscope(gx, gy, gz);
    const float dt = PERIOD_US * 1e-6f;
    // Sagittal-plane inclination from gravity (x along the forearm, z out of the board).
    float accel_tilt = atan2f(-ax, az) * 57.29578f;
    float g = sqrtf(ax * ax + ay * ay + az * az);
    rate_dps = gy;
    float alpha = FILTER_TAU_S / (FILTER_TAU_S + dt);
    if (fabsf(g - 1.0f) > GRAVITY_TOLERANCE_G) {
      // Accelerating hard: trust the gyro alone for this sample.
      flags |= FLAG_ACCEL_DISTURBED;
      tilt_deg += rate_dps * dt;
    } else {
      tilt_deg = alpha * (tilt_deg + rate_dps * dt) + (1.0f - alpha) * accel_tilt;
    }
    if (fabsf(gy) > GYRO_LIMIT_DPS) flags |= FLAG_GYRO_SATURATED;
  } else {
    flags |= FLAG_ACCEL_DISTURBED;  // no fresh data this period
  }

  uint8_t p[12];
  p[0] = 0xA5;
  p[1] = 0x5A;
  p[2] = sequence++;
  put_i16(&p[3], saturate((tilt_deg - zero_deg) * scale * 100.0f));
  put_i16(&p[5], saturate(rate_dps * scale * 10.0f));
  uint16_t ms = (uint16_t)(millis() & 0xFFFF);
  p[7] = ms & 0xFF;
  p[8] = ms >> 8;
  p[9] = flags;
  uint16_t crc = crc16(&p[2], 8);
  p[10] = crc & 0xFF;
  p[11] = crc >> 8;
  Serial.write(p, sizeof p);
}
