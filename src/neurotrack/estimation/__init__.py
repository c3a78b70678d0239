"""State estimation: KF on [v, ω], UKF and EKF on [x, y, θ] (report §2.1, §2.4)."""
