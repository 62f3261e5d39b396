# cross-rs image for the arm64 build with the hardware features (cross.toml points at it):
# Debian 13, for its libcamera 0.4 (the `libcamera` crate 0.7 builds against 0.4 to 0.7; the
# cross-rs images are Ubuntu 20.04, whose libcamera is far older). The same packages as
# scripts/debian-root's cross root, which is what CI builds the arm64 package in (cross-rs
# itself needs Docker, which CI does not have).
FROM debian:trixie-slim
RUN dpkg --add-architecture arm64 \
 && apt-get update \
 && apt-get install --assume-yes --no-install-recommends \
      ca-certificates pkgconf clang libclang-dev g++ gcc-aarch64-linux-gnu g++-aarch64-linux-gnu \
      libc6-dev:arm64 linux-libc-dev:arm64 libcamera-dev:arm64 \
 && rm -rf /var/lib/apt/lists/*
ENV CARGO_TARGET_AARCH64_UNKNOWN_LINUX_GNU_LINKER=aarch64-linux-gnu-gcc \
    CC_aarch64_unknown_linux_gnu=aarch64-linux-gnu-gcc \
    CXX_aarch64_unknown_linux_gnu=aarch64-linux-gnu-g++ \
    PKG_CONFIG_ALLOW_CROSS=1 \
    PKG_CONFIG_LIBDIR=/usr/lib/aarch64-linux-gnu/pkgconfig:/usr/share/pkgconfig
