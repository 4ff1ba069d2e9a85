# Three velopace replicas on one PostgreSQL database, behind nginx, from the
# repository's Dockerfile (docs/operations.md, "Many replicas"):
#
#   docker compose -f docs/compose.yaml up --build
#   docker compose -f docs/compose.yaml logs velopace | grep "api key"   # the first start's key
#
# The API is then on http://127.0.0.1:8080. Change the password before
# exposing anything. Needs Docker Compose 2.23.1 or later (inline configs).
name: velopace

services:
  db:
    image: postgres:15
    environment:
      POSTGRES_USER: velopace
      POSTGRES_PASSWORD: velopace
      POSTGRES_DB: velopace
    volumes:
      - pgdata:/var/lib/postgresql/data
    healthcheck:
      test: ["CMD-SHELL", "pg_isready -U velopace -d velopace"]
      interval: 2s
      retries: 30

  velopace:
    build:
      context: ..
      dockerfile: Dockerfile
    environment:
      DATABASE_URL: postgres://velopace:velopace@db:5432/velopace
      VELOPACE_WORKERS: "1"
    depends_on:
      db:
        condition: service_healthy
    restart: unless-stopped
    deploy:
      replicas: 3

  lb:
    image: nginx:1.27
    restart: unless-stopped
    ports:
      - "127.0.0.1:8080:8080"
    configs:
      - source: nginx
        target: /etc/nginx/conf.d/default.conf
    depends_on:
      - velopace

configs:
  nginx:
    content: |
      # Docker's DNS answers every running replica's address for "velopace";
      # nginx asks it again every 5 s (so replicas that restart or are added
      # are found) and spreads requests over the addresses. ($$ is Compose's
      # escape for nginx's $.)
      resolver 127.0.0.11 valid=5s;
      server {
        listen 8080;
        client_max_body_size 16m;
        set $$velopace http://velopace:8080;
        location / {
          proxy_pass $$velopace;
          proxy_set_header X-Request-Id $$request_id;
          proxy_read_timeout 120s;
        }
      }

volumes:
  pgdata:
