# The base images of Brass services, built by docker/build_base.py (`make base-image`) from
# Debian bookworm (debootstrap --variant=minbase, docker import) and the host's wheel cache,
# offline:
#   --target base       python3, a venv at /opt/brass with the brass SDK and its worker
#                       runtime, and the registry's dataset code workers attach data with
#   --target base-sci   the same, plus numpy, scipy, opencv-python-headless, open3d-cpu and
#                       the Debian libraries Open3D's import links (libusb-1.0-0, libgomp1,
#                       the GL/EGL/X11 loaders)
# The third-party layers come before the brass packages, so a change of the SDK rebuilds
# only the last, small layers of both images.

FROM brass/debian:bookworm AS python
ARG APT_PROXY=""
RUN if [ -n "$APT_PROXY" ]; then \
      printf 'Acquire::http::Proxy "%s";\n' "$APT_PROXY" > /etc/apt/apt.conf.d/01proxy; fi \
 && apt-get update -qq \
 && apt-get install -y -qq --no-install-recommends python3 python3-venv >/dev/null \
 && rm -rf /var/lib/apt/lists/* /var/cache/apt/*.bin /var/cache/apt/archives/*.deb \
           /etc/apt/apt.conf.d/01proxy
# The host's CA bundle, where Debian's ca-certificates never writes: pip in service builds
# trusts what the host's pip trusts.
COPY pip-ca.crt /etc/brass/pip-ca.crt
ENV PIP_CERT=/etc/brass/pip-ca.crt VIRTUAL_ENV=/opt/brass PATH=/opt/brass/bin:$PATH \
    PYTHONUNBUFFERED=1 PIP_DISABLE_PIP_VERSION_CHECK=1 PIP_NO_CACHE_DIR=1 \
    PIP_ROOT_USER_ACTION=ignore LANG=C.UTF-8
RUN echo 'brass:x:10001:10001:brass:/tmp:/usr/sbin/nologin' >> /etc/passwd \
 && echo 'brass:x:10001:' >> /etc/group \
 && mkdir -p /brass/home /brass/payloads /opt/service \
 && chown 10001:10001 /brass/home /brass/payloads

FROM python AS base-deps
COPY wheels/base /tmp/wheels
COPY requirements-base.txt /tmp/requirements-base.txt
RUN python3 -m venv /opt/brass \
 && pip install -q --no-index --find-links /tmp/wheels -r /tmp/requirements-base.txt \
 && python -m compileall -q /opt/brass/lib

FROM python AS base
COPY --from=base-deps /opt/brass /opt/brass
COPY src /tmp/src
RUN pip install -q --no-index --no-deps --no-build-isolation /tmp/src/sdk /tmp/src/registry \
 && rm -rf /tmp/src && python -m compileall -q /opt/brass/lib
# Replicas run with a read-only root: bytecode is compiled now, never at import time.
ENV PYTHONDONTWRITEBYTECODE=1 HOME=/tmp
USER 10001:10001
WORKDIR /tmp

FROM python AS sci-deps
COPY wheels/sci /tmp/wheels
COPY requirements-base.txt requirements-sci.txt /tmp/
RUN python3 -m venv /opt/brass \
 && pip install -q --no-index --find-links /tmp/wheels -r /tmp/requirements-base.txt \
      -r /tmp/requirements-sci.txt \
 && python -m compileall -q /opt/brass/lib

FROM python AS sci-libs
ARG APT_PROXY=""
RUN if [ -n "$APT_PROXY" ]; then \
      printf 'Acquire::http::Proxy "%s";\n' "$APT_PROXY" > /etc/apt/apt.conf.d/01proxy; fi \
 && apt-get update -qq \
 && apt-get install -y -qq --no-install-recommends libusb-1.0-0 libgomp1 libgl1 libegl1 \
      libx11-6 >/dev/null \
 && rm -rf /var/lib/apt/lists/* /var/cache/apt/*.bin /var/cache/apt/archives/*.deb \
           /etc/apt/apt.conf.d/01proxy

FROM sci-libs AS base-sci
COPY --from=sci-deps /opt/brass /opt/brass
COPY src /tmp/src
RUN pip install -q --no-index --no-deps --no-build-isolation /tmp/src/sdk /tmp/src/registry \
 && rm -rf /tmp/src && python -m compileall -q /opt/brass/lib
ENV PYTHONDONTWRITEBYTECODE=1 HOME=/tmp
USER 10001:10001
WORKDIR /tmp
