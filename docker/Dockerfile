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
# numba caches the live frame's compiled kernels (imu_pose/live_frame.py) beside their source, or
# in the user's cache: neither is writable for a system user in an installed image, where numba
# would refuse to import them. So a cache of its own, filled now from the installed package (run
# from /, not this source copy, whose paths the cache would be keyed on), and the daemon starts
# without compiling.
ENV NUMBA_CACHE_DIR=/var/cache/kneestream/numba
RUN cd / && python -c "from service.pipeline import compile_live_kernels; compile_live_kernels()" \
    && chown -R kneestream /var/cache/kneestream
USER kneestream
ENTRYPOINT ["kneestream"]
CMD ["serve"]
