"""State estimation of the ball: the constant-acceleration Kalman filter of thesis 4.2.3."""

from pipeline.estimation.kalman import BallKalman, KalmanParams

__all__ = ["BallKalman", "KalmanParams"]
