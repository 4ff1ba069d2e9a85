# Multi-stage build: compile in the Rust image, run as a non-root user in a
# slim Debian image holding only the binary and the bundled courses.
FROM rust:1.95-slim-bookworm AS build
WORKDIR /src
COPY Cargo.toml Cargo.lock ./
COPY src ./src
COPY benches ./benches
RUN cargo build --release --locked --bin velopace

FROM debian:bookworm-slim
RUN useradd --system --uid 10001 --home-dir /srv/velopace --create-home velopace
COPY --from=build /src/target/release/velopace /usr/local/bin/velopace
COPY courses /srv/velopace/courses
USER velopace
WORKDIR /srv/velopace
ENTRYPOINT ["velopace"]
CMD ["--help"]
