# The companion as a container image, and as a BlueOS extension (the LABELs below are what BlueOS
# reads from an extension's image). Build from the repository's root:
#   docker build -f deploy/Dockerfile -t auv-companion:0.1.0 .
# Run (host networking, the autopilot's serial port, the state folder on the host):
#   docker run --rm --network host --device /dev/ttyACM0 \
#       -v /var/lib/auv-companion:/var/lib/auv-companion auv-companion:0.1.0 \
#       run --mission /var/lib/auv-companion/mission.toml --connect udpin:0.0.0.0:14550 \
#       --checkpoint /var/lib/auv-companion/mission.ckpt
# See docs/deployment.md.
FROM python:3.11-slim

# the package and its dependencies (numpy, pymavlink, filterpy), nothing else kept
COPY pyproject.toml README.md LICENSE MANIFEST.in /src/
COPY companion /src/companion
COPY sim_vehicle /src/sim_vehicle
COPY harness /src/harness
COPY missions /src/missions
RUN pip install --no-cache-dir /src && rm -rf /src

# a non-root user that may open serial ports (dialout), owning the state folder
RUN useradd --system --create-home --uid 1000 --groups dialout auv \
    && mkdir -p /var/lib/auv-companion \
    && auv-companion init /var/lib/auv-companion/examples \
    && chown -R auv:auv /var/lib/auv-companion
USER auv
WORKDIR /var/lib/auv-companion
VOLUME /var/lib/auv-companion
# results worked out once and kept (a large area's lane layout), on the volume
ENV COMPANION_CACHE_DIR=/var/lib/auv-companion/cache

ENTRYPOINT ["auv-companion"]
# the default command: the mission in the state folder, from BlueOS's MAVLink router over UDP,
# resumed from its checkpoint after a restart
CMD ["run", "--mission", "/var/lib/auv-companion/mission.toml", \
     "--connect", "udpin:0.0.0.0:14550", \
     "--checkpoint", "/var/lib/auv-companion/mission.ckpt", \
     "--json", "/var/lib/auv-companion/summary.json"]

# BlueOS extension metadata
LABEL version="0.1.0"
LABEL type="device-integration"
LABEL requirements="core >= 1.1"
LABEL authors='[{"name": "auv-perception-search contributors", "email": ""}]'
LABEL company='{"name": "auv-perception-search contributors", "about": "AUV target search on real-time perception maps", "email": ""}'
LABEL tags='["navigation", "autonomy", "sonar", "search", "mavlink"]'
# where the published repository is (replace OWNER when publishing); BlueOS fills in {tag_name}
LABEL readme="https://raw.githubusercontent.com/OWNER/auv-perception-search/{tag_name}/docs/deployment.md"
LABEL permissions='{\
  "HostConfig": {\
    "NetworkMode": "host",\
    "Binds": ["/usr/blueos/extensions/auv-companion:/var/lib/auv-companion:rw"],\
    "Devices": [{"PathOnHost": "/dev/ttyACM0", "PathInContainer": "/dev/ttyACM0", "CgroupPermissions": "rwm"}],\
    "RestartPolicy": {"Name": "on-failure", "MaximumRetryCount": 5}\
  }\
}'
