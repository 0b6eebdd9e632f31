# Companion-computer image: the offboard app (and its built-in simulator) on a slim Python base, run as a non-root user.
# Every step here is one that CI also runs on each submission (a plain `pip install` of this tree), so the image
# cannot drift from what is tested.
FROM python:3.11-slim

ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1

RUN useradd --create-home --uid 1000 offboard
WORKDIR /opt/offboard
COPY pyproject.toml README.md ./
COPY offboard ./offboard
COPY sitl_stub ./sitl_stub
COPY offboard_bench ./offboard_bench
COPY flightplans ./flightplans
RUN pip install . && rm -rf build *.egg-info

USER offboard
WORKDIR /home/offboard
# MAVLink from PX4's offboard link arrives on UDP 14540 (PX4 SITL sends there; on a vehicle, point mavlink at it).
EXPOSE 14540/udp
ENTRYPOINT ["offboard"]
CMD ["--help"]
