# driftnav with PostgreSQL and a Dask cluster: `docker compose up --build`, then open
# http://127.0.0.1:8000. Only the API is published, on the host's loopback; the database and
# the Dask ports (which run any code sent to them) stay on the compose network.
name: driftnav

x-image: &image
  image: driftnav:latest
  build: .
  pull_policy: build

services:
  api:
    <<: *image
    environment:
      DRIFTNAV_DATABASE_URL: postgresql+psycopg://driftnav:${DRIFTNAV_DB_PASSWORD:-driftnav}@db:5432/driftnav
      DRIFTNAV_DASK_SCHEDULER: tcp://scheduler:8786
    ports:
      - "127.0.0.1:8000:8000"
    volumes:
      - data:/data
    depends_on:
      db:
        condition: service_healthy
      scheduler:
        condition: service_healthy
    restart: unless-stopped

  db:
    image: postgres:15
    environment:
      POSTGRES_USER: driftnav
      POSTGRES_PASSWORD: ${DRIFTNAV_DB_PASSWORD:-driftnav}
      POSTGRES_DB: driftnav
    volumes:
      - pgdata:/var/lib/postgresql/data
    healthcheck:
      test: ["CMD", "pg_isready", "-U", "driftnav", "-d", "driftnav"]
      interval: 5s
      timeout: 5s
      retries: 12
    restart: unless-stopped

  scheduler:
    <<: *image
    command: ["dask", "scheduler", "--host", "0.0.0.0", "--port", "8786", "--dashboard-address", ":8787"]
    healthcheck:
      test: ["CMD", "python", "-c", "import urllib.request as u; u.urlopen('http://localhost:8787/health', timeout=4)"]
      interval: 10s
      timeout: 5s
      retries: 6
    restart: unless-stopped

  worker:
    <<: *image
    command: ["dask", "worker", "tcp://scheduler:8786", "--nworkers", "1", "--nthreads", "1", "--dashboard-address", ":8788"]
    healthcheck:
      test: ["CMD", "python", "-c", "import urllib.request as u; u.urlopen('http://localhost:8788/health', timeout=4)"]
      interval: 10s
      timeout: 5s
      retries: 6
    depends_on:
      scheduler:
        condition: service_healthy
    restart: unless-stopped

volumes:
  data:
  pgdata:
