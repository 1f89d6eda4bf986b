# The scale-out deployment of docs/deployment.md on one Docker host: nginx in front of two API
# replicas (`docker compose up --scale api=N` for more), PostgreSQL, a Dask scheduler and
# workers. Only nginx is published, on loopback; the API, the database and the Dask ports
# (which run any code sent to them) stay on the compose network.
name: driftnav

x-image: &image
  image: driftnav:latest
  build: .
  pull_policy: build

services:
  api:
    <<: *image
    command: ["driftnav", "serve"]
    environment:
      DRIFTNAV_DATABASE_URL: postgresql+psycopg://driftnav:${DRIFTNAV_DB_PASSWORD:-driftnav}@db:5432/driftnav
      DRIFTNAV_DASK_SCHEDULER: tcp://scheduler:8786
      # X-Forwarded-For/-Proto is believed from these addresses: nginx, on this network (no
      # other client reaches the API). Empty (the default), no forwarded header is believed.
      DRIFTNAV_TRUSTED_PROXIES: "*"
    deploy:
      replicas: 2
    volumes:
      - data:/data
    depends_on:
      db:
        condition: service_healthy
      scheduler:
        condition: service_healthy
    restart: unless-stopped

  nginx:
    image: nginx:1.27-alpine
    environment:
      UPSTREAM_SERVERS: "server api:8000 max_fails=3 fail_timeout=10s;"
      LISTEN_ADDRESS: "80"
      ACCESS_LOG: /var/log/nginx/access.log
    volumes:
      - ./deploy/nginx/default.conf.template:/etc/nginx/templates/default.conf.template:ro
    ports:
      - "127.0.0.1:8000:80"
    healthcheck:
      test: ["CMD", "wget", "-q", "-O", "/dev/null", "http://127.0.0.1:80/api/v1/health"]
      interval: 10s
      timeout: 5s
      retries: 6
    depends_on:
      api:
        condition: service_healthy
    restart: unless-stopped

  db:
    image: postgres:15
    command: ["postgres", "-c", "max_connections=200"]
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
    deploy:
      replicas: 2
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
