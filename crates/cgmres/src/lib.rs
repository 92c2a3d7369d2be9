//! C/GMRES nonlinear model predictive control (placeholder; being written under issue 3).
