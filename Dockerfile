# One image for every forcehil service (plant, ft_sensor, robot_server, controller,
# recorder, supervisor). The compose file picks the command.
FROM python:3.11-slim
ENV PYTHONDONTWRITEBYTECODE=1 PYTHONUNBUFFERED=1 MPLBACKEND=Agg
WORKDIR /opt/forcehil
COPY pyproject.toml README.md ./
COPY protocol ./protocol
COPY services ./services
COPY configs ./configs
RUN pip install --no-cache-dir -e ".[cluster]" \
    && python -c "import services.models as m; [m.robot_model(n) for n in m.robot_names()]"
ENV FORCEHIL_CONFIG_DIR=/opt/forcehil/configs
ENTRYPOINT ["forcehil"]
