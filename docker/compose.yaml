# The whole deployment on one Docker host: the ground station's Zenoh router, the sim server (the
# space segment) and one operator console, both Zenoh clients of the router. From this directory:
#
#   cp credentials.txt.example credentials.txt      # then set real passwords (docker/README.md)
#   docker compose up --build                       # console at http://127.0.0.1:8080
#
# Nothing is reachable from outside this host: both published ports are bound to 127.0.0.1.
# docker/README.md says how to open the router to other machines (TLS) and the console (a proxy).
name: era-teleop

services:
  router:
    # The official Zenoh router image (zenohd), pinned to the release of our eclipse-zenoh.
    image: eclipse/zenoh:1.10.2
    init: true
    command: ["-c", "/etc/zenoh/router.json5"]
    volumes:
      - ./router.json5:/etc/zenoh/router.json5:ro
    secrets:
      - zenoh_credentials # -> /run/secrets/zenoh_credentials, router.json5's dictionary_file
    networks: [ground, space]
    ports:
      # For programs on this host (era-console, TeleopClient scripts) with credentials; the compose
      # services reach the router on their compose networks as tcp/router:7447.
      - "127.0.0.1:7447:7447"
    restart: unless-stopped

  sim:
    build:
      context: ..
      dockerfile: docker/Dockerfile
      target: sim
    image: era-teleop-sim
    init: true
    command:
      - --mode
      - client
      - --zenoh-config
      - /run/secrets/sim_zenoh_config
      - --camera-size
      - 640x480
    secrets:
      - sim_zenoh_config
    networks: [space]
    depends_on:
      - router
    restart: unless-stopped

  console:
    build:
      context: ..
      dockerfile: docker/Dockerfile
      target: console
    image: era-teleop-console
    init: true
    # --host 0.0.0.0 is needed inside the container: Docker forwards published ports to the
    # container's network interface, not to its loopback. It is safe because the only way in is the
    # port published below on the host's 127.0.0.1 (viser has no login): other machines cannot
    # reach it, and the console shares its network only with the router (the sim is on another).
    command:
      - --mode
      - client
      - --zenoh-config
      - /run/secrets/console_zenoh_config
      - --host
      - 0.0.0.0
      - --port
      - "8080"
    secrets:
      - console_zenoh_config
    networks: [ground]
    ports:
      - "127.0.0.1:8080:8080"
    depends_on:
      - router
    restart: unless-stopped

# Two networks, as in the picture: the space segment and the ground segment meet only at the router.
networks:
  space: {}
  ground: {}

# Secrets are bind-mounted read-only at /run/secrets/<name>. The era programs run as uid 10001:
# the files must be readable by it (docker/README.md, "Credentials").
secrets:
  zenoh_credentials:
    file: ${ERA_ZENOH_CREDENTIALS:-./credentials.txt} # user:password lines; never committed
  sim_zenoh_config:
    file: ${ERA_SIM_ZENOH_CONFIG:-./sim.json5} # placeholder password: point at a private copy
  console_zenoh_config:
    file: ${ERA_CONSOLE_ZENOH_CONFIG:-./console.json5} # placeholder password: point at a private copy
