# Compose override: run your own controller image in place of forcehil's.
#
#   cp docker-compose.controller.example.yml docker-compose.controller.yml  # then edit it
#   SCENARIO=group2_flat docker compose -f docker-compose.yml \
#     -f docker-compose.controller.yml up --build --abort-on-container-exit
#
# Only the controller service changes. It keeps the environment of
# docker-compose.yml (FORCEHIL_RIG, FORCEHIL_ZENOH_MODE=client,
# FORCEHIL_ZENOH_CONNECT=tcp/zenoh:7447, FORCEHIL_DESIRED_FORCE_N,
# FORCEHIL_TANGENTIAL_VELOCITY_M_S, FORCEHIL_NORMAL, ...; see its header), its
# network and its mounts (./out at /out, $CONTROLLER_DIR or ./controller at
# /controller, read-only). --build builds only the forcehil image of the other
# services; this image is never built by compose.
services:
  controller:
    image: me/my-controller:1   # your image
    pull_policy: if_not_present # pull it if not local ("missing"; this alias also passes compose v1)
    entrypoint: ["/app/controller"]   # the program your image runs
    command: []                 # its arguments ([]: none, and not the image's CMD)
