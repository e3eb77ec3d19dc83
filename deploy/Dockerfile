# The Rust services: one image, the service chosen by the command (see docker-compose.yml).
# Built by deploy/build-images from a context it assembles (no registry is used).
ARG VERSION
FROM openvln-base:${VERSION}
COPY openvln /usr/local/bin/openvln
COPY minilm /opt/openvln/minilm
COPY configs /opt/openvln/configs
ENV OPENVLN_MINILM_DIR=/opt/openvln/minilm
WORKDIR /work
ENTRYPOINT ["/usr/local/bin/openvln"]
