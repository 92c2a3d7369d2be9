//! pvfc: stabilizing predictive visual feedback control for fixed-camera systems.
