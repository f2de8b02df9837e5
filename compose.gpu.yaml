# `docker compose -f compose.yaml -f compose.gpu.yaml up`: the server gets an NVIDIA GPU
# (the NVIDIA Container Toolkit on the host). Without this file the same stack runs on the CPU.
services:
  server:
    deploy:
      resources:
        reservations:
          devices:
            - driver: nvidia
              count: 1
              capabilities: [gpu]
    environment:
      NVIDIA_VISIBLE_DEVICES: all
      NVIDIA_DRIVER_CAPABILITIES: compute,utility
