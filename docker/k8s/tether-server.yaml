# tether-server as map shards: one StatefulSet pod per shard, each with its own persistent
# volume. Pod tether-server-K serves the maps whose name hashes to K (--shard K/N); clients and
# frontends list all shards in order ("tether-server-0.tether-server:50051,...") and route by
# map. N is the replica count and is fixed once maps exist: with another N, maps would hash to
# other shards (see the README, "Scaling out").
apiVersion: v1
kind: Service
metadata:
  name: tether-server
  labels: {app.kubernetes.io/name: tether-server}
spec:
  clusterIP: None  # headless: each shard has its own name, tether-server-K.tether-server
  selector: {app.kubernetes.io/name: tether-server}
  ports:
    - {name: grpc, port: 50051}
    - {name: metrics, port: 9090}
---
apiVersion: apps/v1
kind: StatefulSet
metadata:
  name: tether-server
spec:
  serviceName: tether-server
  replicas: 2  # the number of map shards
  podManagementPolicy: Parallel
  selector:
    matchLabels: {app.kubernetes.io/name: tether-server}
  template:
    metadata:
      labels: {app.kubernetes.io/name: tether-server}
      annotations:
        prometheus.io/scrape: "true"
        prometheus.io/port: "9090"
    spec:
      terminationGracePeriodSeconds: 30  # draining: calls in flight, last live poses persisted
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        runAsGroup: 10001
        fsGroup: 10001
      containers:
        - name: tether-server
          image: tether:latest
          # The shard index is the pod's ordinal (tether-server-K). --insecure lets only the
          # plain-HTTP metrics endpoint listen off loopback: gRPC is TLS.
          command: [sh, -c]
          args:
            - exec tether-server --listen 0.0.0.0:50051 --data-dir /var/lib/tether/maps
              --shard "${HOSTNAME##*-}/2"
              --tls-cert /etc/tether/tls/server.pem --tls-key /etc/tether/tls/server.key
              --auth /etc/tether/tls/policy.json --metrics-listen 0.0.0.0:9090 --insecure
          env:
            - {name: TETHER_SERVER, value: "127.0.0.1:50051"}  # what the probes ask
            - {name: TETHER_TLS_CA, value: /etc/tether/tls/ca.pem}
            - {name: TETHER_TLS_SERVER_NAME, value: tether-server}
          ports:
            - {name: grpc, containerPort: 50051}
            - {name: metrics, containerPort: 9090}
          startupProbe:
            exec: {command: [tether, health, --timeout, "4"]}
            timeoutSeconds: 5  # above the command's own 4 s (the default, 1 s, would cut it off)
            periodSeconds: 2
            failureThreshold: 60  # opening a large store may take a while
          readinessProbe:
            exec: {command: [tether, health, --timeout, "4"]}
            timeoutSeconds: 5  # above the command's own 4 s (the default, 1 s, would cut it off)
            periodSeconds: 5
          livenessProbe:
            exec: {command: [tether, health, --timeout, "4"]}
            timeoutSeconds: 5  # above the command's own 4 s (the default, 1 s, would cut it off)
            periodSeconds: 10
            failureThreshold: 6
          resources:
            requests: {cpu: "1", memory: 1Gi}
            limits: {memory: 8Gi}
          securityContext:
            readOnlyRootFilesystem: true
            allowPrivilegeEscalation: false
            capabilities: {drop: [ALL]}
          volumeMounts:
            - {name: maps, mountPath: /var/lib/tether}
            - {name: tls, mountPath: /etc/tether/tls, readOnly: true}
            - {name: tmp, mountPath: /tmp}
      volumes:
        - name: tls
          secret: {secretName: tether-tls, defaultMode: 0440}
        - name: tmp
          emptyDir: {}
  volumeClaimTemplates:
    - metadata: {name: maps}
      spec:
        accessModes: [ReadWriteOnce]
        resources:
          requests: {storage: 20Gi}
