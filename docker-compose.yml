# forcehil as containers: one service per process plus a Zenoh router.
#
#   SCENARIO=group2_flat docker compose up --build --abort-on-container-exit
#
# runs configs/scenarios/$SCENARIO.yaml in realtime and leaves recording.mcap,
# metrics.json, force.png and the logs in ./out/$SCENARIO/. The supervisor waits
# for every service, starts the run, ends it after the scenario's duration and
# exits; --abort-on-container-exit then stops the rest.
#
# The rig's services build the forcehil image (tag forcehil:latest) from this
# repository; pull_policy "build" makes compose build it instead of first trying
# to pull forcehil:latest from a registry. The controller service does not build:
# it runs an existing image, by default that same forcehil image
# (pull_policy "never": compose builds forcehil:latest before it creates any
# container, and never pulls it).
#
# Swap in your own controller:
# - a program in the forcehil image (it has python with eclipse-zenoh and
#   msgpack): put it in ./controller (or point CONTROLLER_DIR at its directory),
#   which is mounted read-only at /controller, and
#     CONTROLLER_CMD="exec python /controller/my_controller.py" \
#       SCENARIO=group2_flat docker compose up --build --abort-on-container-exit
#   (CONTROLLER_CMD is run by /bin/sh -c in the container).
# - your own image that has /bin/sh and is already local (docker pull / docker
#   build it first; compose does not pull or build it): CONTROLLER_IMAGE=me/ctl:1
#   with CONTROLLER_CMD="exec /app/controller".
# - any other image (pulled from a registry, its own entrypoint, no shell): copy
#   docker-compose.controller.example.yml and pass both files, see that file.
#
# The controller's environment: FORCEHIL_RIG, FORCEHIL_ZENOH_MODE=client,
# FORCEHIL_ZENOH_CONNECT=tcp/zenoh:7447, FORCEHIL_ZENOH_LISTEN="",
# FORCEHIL_RUNTIME=realtime, FORCEHIL_SCENARIO, FORCEHIL_OUT, and the three
# scenario values of protocol/PROTOCOL.md. Compose cannot read the scenario, so
# those three come from compose variables whose defaults are the default
# scenario's (and group2_flat's); set them when $SCENARIO differs:
#   FORCEHIL_DESIRED_FORCE_N          <- DESIRED_FORCE_N          (default 10.0)
#   FORCEHIL_TANGENTIAL_VELOCITY_M_S  <- TANGENTIAL_VELOCITY_M_S  (default 0.005,0.0,0.0)
#   FORCEHIL_NORMAL                   <- NORMAL                   (default 0.0,0.0,1.0)
#
# The launcher's tests derive each service's command and environment from this
# file and run them as local processes, so the two cannot drift.

x-forcehil-env: &forcehil-env
  FORCEHIL_RIG: ${FORCEHIL_RIG:-default}
  FORCEHIL_ZENOH_MODE: client
  FORCEHIL_ZENOH_CONNECT: tcp/zenoh:7447
  FORCEHIL_ZENOH_LISTEN: ""
  FORCEHIL_RUNTIME: realtime
  FORCEHIL_SCENARIO: ${SCENARIO:-default}
  FORCEHIL_OUT: /out/${SCENARIO:-default}

# What every forcehil container shares; no image or build (the controller picks its own).
x-forcehil-common: &forcehil-common
  environment: *forcehil-env
  volumes:
    - ./out:/out
  networks: [rig]
  depends_on: [zenoh]

# The rig's own services: they build the forcehil image.
x-forcehil-service: &forcehil-service
  <<: *forcehil-common
  image: forcehil:latest
  build: .
  pull_policy: build

# The cluster profile's services: the forcehil image, its own network, no Zenoh.
x-forcehil-cluster: &forcehil-cluster
  image: forcehil:latest
  build: .
  pull_policy: build
  profiles: [cluster]
  environment:
    MPLBACKEND: Agg
  volumes:
    - ./out:/out
  networks: [cluster]
  depends_on: [scheduler]

services:
  zenoh:
    image: eclipse/zenoh:1.10.0
    command: ["--listen", "tcp/0.0.0.0:7447", "--no-multicast-scouting"]
    networks: [rig]

  plant:
    <<: *forcehil-service
    command: ["service", "plant", "--scenario", "${SCENARIO:-default}", "--runtime", "realtime"]

  ft_sensor:
    <<: *forcehil-service
    command: ["service", "ft_sensor", "--scenario", "${SCENARIO:-default}", "--runtime", "realtime"]

  robot_server:
    <<: *forcehil-service
    command: ["service", "robot_server", "--scenario", "${SCENARIO:-default}", "--runtime", "realtime"]

  controller:
    <<: *forcehil-common
    image: ${CONTROLLER_IMAGE:-forcehil:latest}
    pull_policy: never
    environment:
      <<: *forcehil-env
      FORCEHIL_DESIRED_FORCE_N: "${DESIRED_FORCE_N:-10.0}"
      FORCEHIL_TANGENTIAL_VELOCITY_M_S: "${TANGENTIAL_VELOCITY_M_S:-0.005,0.0,0.0}"
      FORCEHIL_NORMAL: "${NORMAL:-0.0,0.0,1.0}"
    volumes:
      - ./out:/out
      # Short syntax: Docker creates the host directory if it does not exist.
      - ${CONTROLLER_DIR:-./controller}:/controller:ro
    entrypoint: ["/bin/sh", "-c"]
    command: ["${CONTROLLER_CMD:-exec forcehil service controller --runtime realtime}"]

  recorder:
    <<: *forcehil-service
    command: ["service", "recorder", "--scenario", "${SCENARIO:-default}", "--runtime", "realtime",
              "--out", "/out/${SCENARIO:-default}", "--write-outputs"]

  supervisor:
    <<: *forcehil-service
    command: ["service", "clock", "--scenario", "${SCENARIO:-default}", "--runtime", "realtime"]

  # -- profile "ros2": a ROS 2 controller through the bridge (docs/ros2.md) -------------
  #
  #   SCENARIO=default docker compose --profile ros2 up --build --scale controller=0 \
  #       --abort-on-container-exit
  #
  # runs the ROS 2 bridge (`forcehil ros2-bridge`) as the rig's controller; --scale
  # controller=0 leaves out the Zenoh controller. Your ROS 2 nodes join over DDS: in a
  # container on the "rig" network, with the same ROS_DOMAIN_ID (default 0) and
  # discovery range (default SUBNET). The bridge declares the controller token once a
  # node subscribes to the wrench topic; the supervisor waits for that.
  ros2:
    <<: *forcehil-service
    profiles: [ros2]
    environment:
      <<: *forcehil-env
      ROS_DOMAIN_ID: "${ROS_DOMAIN_ID:-0}"
      ROS_AUTOMATIC_DISCOVERY_RANGE: "${ROS_AUTOMATIC_DISCOVERY_RANGE:-SUBNET}"
    command: ["ros2-bridge", "--scenario", "${SCENARIO:-default}", "--runtime", "realtime"]

  # -- profile "cluster": a sweep on a Dask cluster (docs/suite.md) --------------------
  #
  #   SCENARIO=default docker compose --profile cluster up --build --scale worker=4 \
  #       --abort-on-container-exit client
  #
  # runs `forcehil suite --quick` with its cases on the workers, one complete rig per
  # case on each worker's own loopback (no Zenoh router), and leaves suite.md,
  # suite.json and the runs in ./out/suite-$SCENARIO/ (./out is /out everywhere, so
  # the workers write where the client reads). A worker that dies is retried once on
  # another (allowed-failures 1), then its case is reported as failed.
  # DASK_SCHEDULER_HOST / _PORT and DASK_SCHEDULER (host:port) are for the tests,
  # which run these commands as local processes on loopback.
  scheduler:
    <<: *forcehil-cluster
    entrypoint: ["dask"]
    command: ["scheduler", "--host", "${DASK_SCHEDULER_HOST:-0.0.0.0}",
              "--port", "${DASK_SCHEDULER_PORT:-8786}", "--no-dashboard"]
    environment:
      DASK_DISTRIBUTED__SCHEDULER__ALLOWED_FAILURES: "1"
    depends_on: []

  worker:
    <<: *forcehil-cluster
    entrypoint: ["dask"]
    # One case at a time per worker, each in a worker process of its own.
    command: ["worker", "tcp://${DASK_SCHEDULER:-scheduler:8786}", "--nworkers", "1",
              "--nthreads", "1", "--no-dashboard"]

  client:
    <<: *forcehil-cluster
    command: ["suite", "--cluster", "tcp://${DASK_SCHEDULER:-scheduler:8786}", "--quick",
              "--scenario", "${SCENARIO:-default}", "--out", "/out/suite-${SCENARIO:-default}"]
    depends_on: [scheduler, worker]

networks:
  rig: {}
  cluster: {}
