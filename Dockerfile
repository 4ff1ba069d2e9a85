# Multi-stage build: compile in the Rust image; run as a non-root user in a
# slim Debian image holding only the binary and the migrations (which the
# binary also embeds; they are shipped for operators to read).
FROM rust:1.95-slim-bookworm AS build
WORKDIR /src
COPY Cargo.toml Cargo.lock build.rs ./
COPY src ./src
COPY migrations ./migrations
COPY openapi ./openapi
COPY courses ./courses
COPY benches ./benches
RUN cargo build --release --locked --bin velopace

FROM debian:bookworm-slim
RUN useradd --system --uid 10001 --home-dir /srv/velopace --create-home velopace
COPY --from=build /src/target/release/velopace /usr/local/bin/velopace
COPY migrations /srv/velopace/migrations
USER velopace
WORKDIR /srv/velopace
ENV VELOPACE_ADDR=0.0.0.0:8080 DATABASE_URL=/srv/velopace/data/velopace.db
RUN mkdir -p /srv/velopace/data
VOLUME /srv/velopace/data
EXPOSE 8080
ENTRYPOINT ["velopace"]
CMD ["serve"]
