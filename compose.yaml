# NAVREN on one workstation: `docker compose up`, then open http://127.0.0.1:8000/.
#   router   the official Zenoh router (zenohd), the only link between server and vehicles
#   server   the control panel: training sessions, learner, replay store, checkpoints (/data)
#   sim      one pybullet vehicle in the hallway; `--scale sim=4` gives four, each its own id
#   trainer  starts a training session once all of the above are healthy: the sims together as one
#            fleet (one replay, one learner; NAVREN_TRAIN_FLEET=false: one session per vehicle)
#   drone    (profile drone) a real AR.Drone 2.0 instead of the sim, see the README
# GPU: add `-f compose.gpu.yaml`. Settings are NAVREN_* variables (the shell or .env);
# the ones left empty below pass through only when set.
name: navren

x-bus: &bus
  NAVREN_ROUTER: tcp/router:7447
  NAVREN_PREFIX: ${NAVREN_PREFIX:-navren}

# The bus has access control: `access` makes the credentials once (into the navren-bus volume)
# and the router's configuration; each service connects as its role (server/access.py).

x-client: &client
  build:
    context: .
    dockerfile: docker/client.Dockerfile
  image: navren-client:0.1.0

x-health: &health
  interval: 10s
  timeout: 8s
  retries: 6
  start_period: 20s

services:
  access:
    image: navren-server:0.1.0
    # One shot: credentials for the server, the sims and the drone (kept once made), and the
    # router's authentication and access-control configuration.
    command: ["access", "--dir", "/bus", "--vehicles", "drone0"]
    environment:
      NAVREN_PREFIX: ${NAVREN_PREFIX:-navren}
    volumes:
      - navren-bus:/bus
    healthcheck:
      test: ["CMD", "navren", "probe", "fresh", "/bus/router.json5", "--max-age", "31536000"]
      <<: *health
    restart: "no"

  router:
    # The zenoh version the project's eclipse-zenoh (pyproject: 1.10.*) speaks.
    image: eclipse/zenoh:1.10.2
    # Containers do not pass multicast, and endpoints are explicit anyway. The REST API
    # stays inside the container, for the healthcheck only.
    command: ["-c", "/bus/router.json5", "-l", "tcp/0.0.0.0:7447", "--no-multicast-scouting",
              "--rest-http-port", "127.0.0.1:8000"]
    volumes:
      - navren-bus:/bus:ro
    depends_on:
      access:
        condition: service_completed_successfully
    ports:
      # On the host's loopback: the drone profile (host network) and native tools reach it here.
      - "${ROUTER_PUBLISH:-127.0.0.1:7447}:7447"
    healthcheck:
      test: ["CMD", "wget", "-q", "-O", "/dev/null", "http://127.0.0.1:8000/@/*/router"]
      <<: *health
      start_period: 5s
    restart: unless-stopped

  server:
    build:
      context: .
      dockerfile: docker/server.Dockerfile
      args:
        TORCH_INDEX_URL: ${TORCH_INDEX_URL:-https://pypi.org/simple}
    image: navren-server:0.1.0
    # Bound to all interfaces inside the container, so the panel requires its bearer token;
    # published on the host's loopback only unless PANEL_PUBLISH says otherwise.
    command: ["panel", "--host", "0.0.0.0", "--port", "8000", "--data-dir", "/data"]
    environment:
      <<: *bus
      NAVREN_USER: server
      NAVREN_PASSWORD_FILE: /bus/server.password
      NAVREN_PANEL_TOKEN:
      NAVREN_PANEL_TOKEN_FILE: /data/panel-token
      NAVREN_PANEL_CORS_ORIGINS:
      NAVREN_PANEL_ALLOWED_HOSTS:
    ports:
      - "${PANEL_PUBLISH:-127.0.0.1:8000}:8000"
    volumes:
      - navren-data:/data
      - navren-bus:/bus:ro
    # Vehicles start first so that they stop last: on the way down the server ends its
    # sessions (a final checkpoint) while the vehicles still answer.
    depends_on:
      router:
        condition: service_healthy
      sim:
        condition: service_started
        required: false
      drone:
        condition: service_started
        required: false
    healthcheck:
      test: ["CMD", "navren", "probe", "panel", "http://127.0.0.1:8000"]
      <<: *health
      start_period: 60s
    # Running sessions write their last checkpoint on the way down.
    stop_grace_period: 60s
    restart: unless-stopped

  sim:
    <<: *client
    # {hostname} is the container's own name, distinct for each replica of --scale.
    command: ["sim", "--arena", "hallway", "--vehicle", "sim-{hostname}"]
    environment:
      <<: *bus
      NAVREN_USER: sims
      NAVREN_PASSWORD_FILE: /bus/sims.password
      NAVREN_SIM_WIDTH:
      NAVREN_SIM_HEIGHT:
      NAVREN_SIM_RANDOMIZE_COLORS:
    volumes:
      - navren-bus:/bus:ro
    depends_on:
      router:
        condition: service_healthy
    healthcheck:
      test: ["CMD", "navren", "probe", "vehicle", "sim-{hostname}"]
      <<: *health
    restart: unless-stopped

  trainer:
    <<: *client
    command: ["autotrain", "--panel", "http://server:8000", "--heartbeat", "/tmp/navren-autotrain.alive"]
    environment:
      NAVREN_PANEL_TOKEN:
      NAVREN_PANEL_TOKEN_FILE: /data/panel-token
      NAVREN_TRAIN_EXPERT:
      NAVREN_TRAIN_ONLINE:
      NAVREN_TRAIN_PRETRAIN:
      NAVREN_TRAIN_PRESET:
      NAVREN_TRAIN_DEPTH:
      NAVREN_TRAIN_EXPERT_SOURCE:
      NAVREN_TRAIN_KINDS:
      NAVREN_TRAIN_MAX_SESSIONS:
      NAVREN_TRAIN_FLEET: ${NAVREN_TRAIN_FLEET:-true}
    volumes:
      - navren-data:/data:ro
    depends_on:
      router:
        condition: service_healthy
      server:
        condition: service_healthy
      sim:
        condition: service_healthy
    healthcheck:
      test: ["CMD", "navren", "probe", "fresh", "/tmp/navren-autotrain.alive", "--max-age", "30"]
      <<: *health
    restart: unless-stopped

  drone:
    <<: *client
    profiles: [drone]
    # The host's own network: the drone (192.168.1.1 on the host's Wi-Fi) answers navdata
    # to the sender's address and port, and AT commands go out every 20 ms; no NAT between.
    # The router is then the one published on the host's loopback.
    network_mode: host
    command: ["drone", "--host", "192.168.1.1", "--vehicle", "drone0"]
    environment:
      NAVREN_ROUTER: tcp/127.0.0.1:7447
      NAVREN_PREFIX: ${NAVREN_PREFIX:-navren}
      NAVREN_USER: vehicle-drone0
      NAVREN_PASSWORD_FILE: /bus/vehicle-drone0.password
    volumes:
      - navren-bus:/bus:ro
    depends_on:
      router:
        condition: service_healthy
    healthcheck:
      test: ["CMD", "navren", "probe", "vehicle", "drone0"]
      <<: *health
    restart: unless-stopped

volumes:
  navren-data:
  navren-bus:
