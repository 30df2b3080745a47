"""Response analysis: phase lag, amplitude ratio, distortion, step figures."""
