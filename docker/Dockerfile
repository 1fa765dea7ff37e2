# The kneestream daemon (and its replay and listen tools) in a container.
#   docker build -f docker/Dockerfile -t kneestream .
#   docker run --rm --network host kneestream serve --device knee1
FROM python:3.11-slim

# torch's CPU wheel from its own index: the default index would pull a multi-GB CUDA build.
RUN pip install --no-cache-dir --index-url https://download.pytorch.org/whl/cpu torch==2.13.0
WORKDIR /opt/kneestream
COPY pyproject.toml README.md ./
COPY imu_pose imu_pose
COPY aepm aepm
COPY fusion fusion
COPY service service
RUN pip install --no-cache-dir . && useradd --system kneestream
USER kneestream
ENTRYPOINT ["kneestream"]
CMD ["serve"]
