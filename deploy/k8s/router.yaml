# One Zenoh router per node (DaemonSet). Routers find each other through the headless Service
# bikvil-router-mesh (all router pod IPs, ready or not) and connect to every router already running
# (router_mesh.py), so the routers form one mesh across the machines. Services reach the router of their
# own node through bikvil-router, whose internalTrafficPolicy Local keeps the traffic on the node.
apiVersion: apps/v1
kind: DaemonSet
metadata:
  name: router
  namespace: bikvil
  labels: {app.kubernetes.io/part-of: bikvil, app.kubernetes.io/component: router}
spec:
  selector:
    matchLabels: {app.kubernetes.io/part-of: bikvil, app.kubernetes.io/component: router}
  updateStrategy: {type: RollingUpdate, rollingUpdate: {maxUnavailable: 1}}
  template:
    metadata:
      labels: {app.kubernetes.io/part-of: bikvil, app.kubernetes.io/component: router}
    spec:
      # the image's unprivileged user; files on the volumes belong to its group
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        runAsGroup: 10001
        fsGroup: 10001
        seccompProfile: {type: RuntimeDefault}
      containers:
        - name: router
          image: bikvil/router:0.1.0
          imagePullPolicy: IfNotPresent
          securityContext:
            readOnlyRootFilesystem: true
            allowPrivilegeEscalation: false
            capabilities: {drop: [ALL]}
          resources:
            requests: {cpu: 100m, memory: 128Mi}
            limits: {memory: 256Mi}
          command: ["/opt/bikvil/entrypoint.sh", "python", "/opt/bikvil/router_mesh.py"]
          env:
            - {name: BIKVIL_SERVICE, value: router}
            # TLS with mutual authentication (Secret bikvil-certs-router); the access rules are the
            # image's /opt/bikvil/zenoh/access.json5 (deploy/zenoh/, generated from the topic registry)
            - {name: BIKVIL_TLS_DIR, value: /certs}
            - {name: BIKVIL_ROUTER_MESH, value: bikvil-router-mesh.bikvil.svc.cluster.local}
            - name: POD_IP
              valueFrom: {fieldRef: {fieldPath: status.podIP}}
            - {name: BIKVIL_LOG_LEVEL, value: INFO}
          ports:
            - {name: zenoh, containerPort: 7447, protocol: TCP}
          readinessProbe:
            exec: {command: ["python", "-m", "bikvil_router.health", "tls/127.0.0.1:7447"]}
            periodSeconds: 10
            timeoutSeconds: 8
          livenessProbe:
            exec: {command: ["python", "-m", "bikvil_router.health", "tls/127.0.0.1:7447"]}
            initialDelaySeconds: 20
            periodSeconds: 20
            timeoutSeconds: 8
          volumeMounts:
            - {name: certs, mountPath: /certs, readOnly: true}
            - {name: tmp, mountPath: /tmp}
      volumes:
        - name: certs
          secret: {secretName: bikvil-certs-router, defaultMode: 0440}
        - name: tmp
          emptyDir: {medium: Memory, sizeLimit: 256Mi}
---
apiVersion: v1
kind: Service
metadata:
  name: bikvil-router-mesh
  namespace: bikvil
  labels: {app.kubernetes.io/part-of: bikvil, app.kubernetes.io/component: router}
spec:
  clusterIP: None
  publishNotReadyAddresses: true
  selector: {app.kubernetes.io/part-of: bikvil, app.kubernetes.io/component: router}
  ports:
    - {name: zenoh, port: 7447, targetPort: 7447, protocol: TCP}
---
apiVersion: v1
kind: Service
metadata:
  name: bikvil-router
  namespace: bikvil
  labels: {app.kubernetes.io/part-of: bikvil, app.kubernetes.io/component: router}
spec:
  internalTrafficPolicy: Local
  selector: {app.kubernetes.io/part-of: bikvil, app.kubernetes.io/component: router}
  ports:
    - {name: zenoh, port: 7447, targetPort: 7447, protocol: TCP}
