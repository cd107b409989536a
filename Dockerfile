# One image for every forcehil service (plant, ft_sensor, robot_server, controller,
# recorder, supervisor). The compose file picks the command.
FROM python:3.11-slim
ENV PYTHONDONTWRITEBYTECODE=1 PYTHONUNBUFFERED=1 MPLBACKEND=Agg
WORKDIR /opt/forcehil
# The locked versions (uv.lock), as scripts/setup.sh installs them, so that a recording
# made in the image has the bits of one made from a clone.
COPY pyproject.toml uv.lock README.md ./
RUN pip install --no-cache-dir uv==0.13.15 \
    && uv export --locked --no-emit-project --extra cluster --extra mujoco --extra ros2 -o /tmp/locked.txt \
    && uv pip install --system --no-cache --compile-bytecode -r /tmp/locked.txt
COPY protocol ./protocol
COPY services ./services
COPY configs ./configs
# Compiled at build time: with PYTHONDONTWRITEBYTECODE=1 nothing is cached at run time,
# and every service start would compile every import (scripts/setup.sh, --compile-bytecode).
RUN uv pip install --system --no-cache --no-deps -e . \
    && python -m compileall -q protocol services \
    && python -c "import services.models as m; [m.robot_model(n) for n in m.robot_names()]"
ENV FORCEHIL_CONFIG_DIR=/opt/forcehil/configs
ENTRYPOINT ["forcehil"]
