"""gyro_allan: Allan-deviation noise identification for MEMS gyroscopes (IEEE Std 952)."""

__version__ = "0.1.0"
