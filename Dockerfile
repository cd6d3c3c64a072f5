# holdfast HTTP service: `docker build -t holdfast .` then
# `docker run -p 8080:8080 -v holdfast-data:/data holdfast`.
# scripts/check-image builds this file with buildah and runs the image (entrypoint, HEALTHCHECK, a job).

FROM rust:1-bookworm AS builder
WORKDIR /build
COPY . .
RUN cargo build --release --locked --bin holdfast \
    && install -D -m 0755 target/release/holdfast /out/bin/holdfast \
    && mkdir -p /out/share/holdfast \
    && cp -r fixtures /out/share/holdfast/fixtures

FROM debian:bookworm-slim AS runtime
# The binary links only glibc, libm and libgcc_s (SQLite is compiled in).
RUN useradd --system --uid 10001 --create-home --home-dir /home/holdfast holdfast \
    && mkdir -p /data \
    && chown holdfast:holdfast /data
COPY --from=builder /out/bin/holdfast /usr/local/bin/holdfast
COPY --from=builder /out/share/holdfast /usr/local/share/holdfast
USER holdfast
VOLUME /data
EXPOSE 8080
# The slim image has no curl: the binary probes itself.
HEALTHCHECK --interval=10s --timeout=3s --start-period=5s --retries=3 \
    CMD ["holdfast", "healthcheck", "--addr", "127.0.0.1:8080"]
ENTRYPOINT ["holdfast"]
CMD ["serve", "--addr", "0.0.0.0:8080", "--data-dir", "/data", \
     "--fixtures-dir", "/usr/local/share/holdfast/fixtures", "--log-format", "json"]
