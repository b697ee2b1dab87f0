"""Sensor models (IMU, magnetometer, GNSS, barometer, wheel encoders, motion capture), seeded."""
