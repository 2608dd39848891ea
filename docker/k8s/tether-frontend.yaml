# tether-frontend as map shards too: pod tether-frontend-K registers the scans of the maps of
# shard K (--shard K/M), keeps their keyframes on its own persistent volume and delivers each
# map's nodes and edges to that map's server shard (--backend lists all of them, in order).
# A whole map stays on one frontend: inter-robot place recognition needs all of its keyframes,
# and its trajectories are registered there in parallel (--workers). M need not equal N.
apiVersion: v1
kind: Service
metadata:
  name: tether-frontend
  labels: {app.kubernetes.io/name: tether-frontend}
spec:
  clusterIP: None  # headless: tether-frontend-K.tether-frontend
  selector: {app.kubernetes.io/name: tether-frontend}
  ports:
    - {name: grpc, port: 50052}
    - {name: metrics, port: 9090}
---
apiVersion: apps/v1
kind: StatefulSet
metadata:
  name: tether-frontend
spec:
  serviceName: tether-frontend
  replicas: 3  # the number of frontend shards
  podManagementPolicy: Parallel
  selector:
    matchLabels: {app.kubernetes.io/name: tether-frontend}
  template:
    metadata:
      labels: {app.kubernetes.io/name: tether-frontend}
      annotations:
        prometheus.io/scrape: "true"
        prometheus.io/port: "9090"
    spec:
      terminationGracePeriodSeconds: 30
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        runAsGroup: 10001
        fsGroup: 10001
      containers:
        - name: tether-frontend
          image: tether:latest
          command: [sh, -c]
          args:
            - exec tether-frontend --listen 0.0.0.0:50052 --data-dir /var/lib/tether/keyframes
              --shard "${HOSTNAME##*-}/3"
              --backend tether-server-0.tether-server:50051,tether-server-1.tether-server:50051
              --backend-tls-ca /etc/tether/tls/ca.pem --backend-tls-server-name tether-server
              --backend-token-file /etc/tether/tls/frontend.token
              --tls-cert /etc/tether/tls/server.pem --tls-key /etc/tether/tls/server.key
              --auth /etc/tether/tls/policy.json --metrics-listen 0.0.0.0:9090 --insecure
          env:
            - {name: TETHER_SERVER, value: "127.0.0.1:50052"}
            - {name: TETHER_TLS_CA, value: /etc/tether/tls/ca.pem}
            - {name: TETHER_TLS_SERVER_NAME, value: tether-frontend}
          ports:
            - {name: grpc, containerPort: 50052}
            - {name: metrics, containerPort: 9090}
          startupProbe:
            exec: {command: [tether, health, --timeout, "4"]}
            timeoutSeconds: 5  # above the command's own 4 s (the default, 1 s, would cut it off)
            periodSeconds: 2
            failureThreshold: 60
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
            requests: {cpu: "2", memory: 2Gi}
            limits: {memory: 8Gi}
          securityContext:
            readOnlyRootFilesystem: true
            allowPrivilegeEscalation: false
            capabilities: {drop: [ALL]}
          volumeMounts:
            - {name: keyframes, mountPath: /var/lib/tether}
            - {name: tls, mountPath: /etc/tether/tls, readOnly: true}
            - {name: tmp, mountPath: /tmp}
      volumes:
        - name: tls
          secret: {secretName: tether-tls, defaultMode: 0440}
        - name: tmp
          emptyDir: {}
  volumeClaimTemplates:
    - metadata: {name: keyframes}
      spec:
        accessModes: [ReadWriteOnce]
        resources:
          requests: {storage: 50Gi}
