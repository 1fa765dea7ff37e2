# A Zenoh router, the daemon as its client, and a replay of a walk through it.
#   docker compose -f docker/compose.yaml up --build
# The mocap comes from KNEESTREAM_DATA (default ../../shared/data, read-only).
services:
  router:
    image: eclipse/zenoh:1.10.2
    command: ["--no-multicast-scouting", "--listen", "tcp/0.0.0.0:7447"]

  daemon:
    build: { context: .., dockerfile: docker/Dockerfile }
    command: ["serve", "--device", "knee1", "--mode", "client", "--connect", "tcp/router:7447"]
    depends_on: [router]

  replay:
    build: { context: .., dockerfile: docker/Dockerfile }
    command: ["replay", "/data/h36m/S5/walking_1.txt.xz", "--format", "h36m", "--device", "knee1",
              "--mode", "client", "--connect", "tcp/router:7447", "--loop"]
    volumes: ["${KNEESTREAM_DATA:-../../shared/data}:/data:ro"]
    depends_on: [daemon]

  listen:
    build: { context: .., dockerfile: docker/Dockerfile }
    command: ["listen", "--device", "knee1", "--mode", "client", "--connect", "tcp/router:7447", "--truth"]
    depends_on: [daemon]
